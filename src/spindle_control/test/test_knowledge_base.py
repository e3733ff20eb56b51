"""Knowledge base of models and gains keyed by cutterhead mass and speed (section 7.6), YAML."""
import math

import numpy as np
import pytest

from spindle_control.controller import ControllerConfig, Mode, SpindleController
from planer_tools import thesis_reference
from spindle_control.inter_sample import InterSampleModel
from spindle_control.plant_model import StateSpaceModel
from spindle_control.knowledge_base import KnowledgeBase, KnowledgeBaseEntry, KnowledgeBaseError

pytestmark = pytest.mark.unit


def appendix_b_model():
    """The thesis' identified Appendix B model: a published plant model the tests know."""
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


LIFTED_TAPS = np.outer(np.linspace(0.1, 1.0, 10), [0.0, 0.05, 0.04, 0.02, 0.01])   # an inter-sample FIR


def entry(mass, rpm, alpha=1e3):
    return KnowledgeBaseEntry(mass, rpm, appendix_b_model(), alpha, 1.0, 1e7, 1.0, None,
                              InterSampleModel(LIFTED_TAPS, 1e-3, fit_pct=97.0), 4, 96.0)


def test_roundtrip_and_reload_at_start(tmp_path):
    kb = KnowledgeBase()
    for mass in (0.0, 106.0, 190.0, 293.0):
        for rpm in (1000.0, 3000.0):
            kb.store(entry(mass, rpm, alpha=mass + rpm))
    path = tmp_path / "kb" / "gains.yaml"
    kb.save(path)
    kb2 = KnowledgeBase.load(path)
    assert len(kb2) == 8
    e = kb2.lookup(293.0, 2900.0)
    assert e.rpm == 3000.0 and e.alpha == 3293.0
    assert np.allclose(e.model.a, appendix_b_model().a) and np.array_equal(e.inter_sample.taps, LIFTED_TAPS)
    assert kb2.lookup(291.0, 900.0).rpm == 1000.0           # same cutterhead within 5 g
    assert kb2.lookup(500.0, 1000.0) is None                # unknown cutterhead
    ctl = SpindleController(ControllerConfig(**e.gains()), e.model, e.inter_sample)
    assert ctl.mode is Mode.TRACKING


def test_store_replaces_same_key(tmp_path):
    kb = KnowledgeBase()
    kb.store(entry(293.0, 3000.0, alpha=1.0))
    kb.store(entry(293.0, 3000.0, alpha=2.0))
    assert len(kb) == 1 and kb.lookup(293.0, 3000.0).alpha == 2.0


def test_missing_and_malformed_files(tmp_path):
    assert len(KnowledgeBase.load(tmp_path / "none.yaml")) == 0
    with pytest.raises(KnowledgeBaseError, match="no such"):
        KnowledgeBase.load(tmp_path / "none.yaml", missing_ok=False)
    bad = tmp_path / "bad.yaml"
    bad.write_text("entries: [ {rpm: 3000} ]\n")
    with pytest.raises(KnowledgeBaseError, match=r"entries\[0\]: missing field 'cutterhead_mass_g'"):
        KnowledgeBase.load(bad)
    bad.write_text("entries: [ {cutterhead_mass_g: 293, rpm: .nan, alpha: 1, model: {}} ]\n")
    with pytest.raises(KnowledgeBaseError, match="rpm"):
        KnowledgeBase.load(bad)
    bad.write_text("entries: [: : :\n")
    with pytest.raises(KnowledgeBaseError, match="not valid YAML"):
        KnowledgeBase.load(bad)
    good = entry(293.0, 3000.0).to_dict()
    good["model"]["a"] = [[math.nan]]
    kb = KnowledgeBase()
    with pytest.raises(KnowledgeBaseError):
        KnowledgeBaseEntry.from_dict(good)
    del kb


def test_unreadable_knowledge_base_is_one_clear_error(tmp_path):
    with pytest.raises(KnowledgeBaseError, match=r"cannot read \(Is a directory\); expected a YAML"):
        KnowledgeBase.load(tmp_path)
    binary = tmp_path / "kb.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(KnowledgeBaseError) as err:
        KnowledgeBase.load(binary)
    assert "\n" not in str(err.value)
