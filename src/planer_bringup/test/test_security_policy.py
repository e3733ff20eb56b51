"""The SROS2 policy (security/planer_policy.xml) says what the one-commander rule says, topic for topic.

The wheels' Fast DDS is built without DDS security, so the policy cannot be enforced here; this checks that
it is well-formed, covers every topic of the contract, and grants the command and reference topics to the
nodes the driver and the controller accept, and to no one else.
"""
import xml.etree.ElementTree as ET
from pathlib import Path

from planer_tools import contract
import pytest

pytestmark = pytest.mark.unit

POLICY = Path(__file__).resolve().parents[1] / "security" / "planer_policy.xml"


def _grants():
    """(enclave, node) -> {"publish": set, "subscribe": set, "reply": set, "request": set}"""
    out = {}
    root = ET.parse(POLICY).getroot()
    assert root.tag == "policy" and root.get("version") == "0.2.0"
    for enclave in root.iter("enclave"):
        for profile in enclave.iter("profile"):
            kinds = ("publish", "subscribe", "reply", "request", "execute", "call")
            g = out.setdefault((enclave.get("path"), profile.get("node")), {k: set() for k in kinds})
            for group in list(profile.iter("topics")) + list(profile.iter("services")) + list(profile.iter("actions")):
                for kind in g:
                    if group.get(kind) == "ALLOW":
                        g[kind] |= {"/" + e.text.strip().lstrip("/") for e in group}
    return out


def _who(kind, name):
    name = "/" + name.lstrip("/")      # the contract's relative names, as the policy's are read
    return {node for (_, node), g in _grants().items() if name in g[kind]}


def test_only_the_controller_may_command_and_only_the_two_reference_nodes_may_set_references():
    assert _who("publish", contract.ACTUATOR_COMMAND) == {"lqg_controller"}
    assert _who("subscribe", contract.ACTUATOR_COMMAND) == {"spindle_plant"}
    assert _who("publish", contract.RUNOUT_REFERENCE) == {"runout_reference", "runout_corrector"}
    assert _who("publish", contract.SPINDLE_SAMPLE) == {"spindle_plant"}
    assert _who("execute", contract.IDENTIFY_ACTION) == {"lqg_controller"}


def test_every_contract_topic_has_a_publisher_and_a_subscriber_in_the_policy():
    topics = [v for k, v in vars(contract).items() if k.isupper() and isinstance(v, str) and k != "IDENTIFY_ACTION"]
    assert len(topics) >= 12
    for topic in topics:
        assert _who("publish", topic), f"{topic}: no enclave may publish it"
        if topic not in (contract.DIAGNOSTICS, contract.DEFECT_DIAGNOSIS, contract.GROUND_TRUTH_QUALITY,
                         contract.CAMERA_IMAGE, contract.CAMERA_INFO):     # for viewers and recorders
            assert _who("subscribe", topic), f"{topic}: no enclave may subscribe to it"


def test_one_enclave_per_node_process():
    paths = [p for p, _ in _grants()]
    assert len(set(paths)) == 7 and all(p.startswith("/planer/") for p in paths)
