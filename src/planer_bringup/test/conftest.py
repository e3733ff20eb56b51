"""Shared fixtures: one identification of each simulated plant per test session (~2 s each)."""
import pytest


@pytest.fixture(scope="session")
def rig_identification():
    from planer_bringup.scenarios import identify_on_machine
    return identify_on_machine("rig", seed=0)


@pytest.fixture(scope="session")
def appendix_b_identification():
    from planer_bringup.scenarios import identify_on_machine
    return identify_on_machine("appendix-b", seed=0)
