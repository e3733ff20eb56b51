"""The SROS2 policy (security/planer_policy.xml) says what the one-commander rule says, topic for topic, and
covers what the live graph really does.

The wheels' Fast DDS is built without DDS security, so the policy cannot be enforced here; this checks that
it is well-formed, covers every topic of the contract, and grants the command and reference topics to the
nodes the driver and the controller accept, and to no one else; and, on the launched graph, that every
node's publishers, subscriptions, services and clients are granted to it (``ros2 security generate_policy``
reads the same introspection calls).
"""
import fnmatch
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from planer_tools import contract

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
    assert len(set(paths)) == 8 and all(p.startswith("/planer/") for p in paths)     # machine_frames too


# --- the live graph against the policy (what ``ros2 security generate_policy`` reads from it) ---
ACTION_SERVICES = ("send_goal", "cancel_goal", "get_result")     # an action's hidden services and topics
ACTION_TOPICS = ("feedback", "status")


def _resolve(expression: str, ns: str, node: str) -> str:
    """A policy expression as a fully qualified name: ``~x`` under the node, ``x`` under the profile's ns."""
    base = ns.rstrip("/")
    if expression.startswith("~"):
        return f"{base}/{node}/{expression[1:].lstrip('/')}"
    return expression if expression.startswith("/") else f"{base}/{expression}"


def _profiles():
    """(ns, node) -> {kind: set of fully qualified patterns} for topics (publish, subscribe), services (reply,
    request) and actions (execute, call)."""
    out = {}
    for profile in ET.parse(POLICY).getroot().iter("profile"):
        ns, node = profile.get("ns"), profile.get("node")
        g = out.setdefault((ns, node), {k: set() for k in ("publish", "subscribe", "reply", "request", "execute",
                                                             "call")})
        for group in profile:
            for kind in g:
                if group.get(kind) == "ALLOW":
                    g[kind] |= {_resolve(e.text.strip(), ns, node) for e in group}
    return out


def _split_actions(names: set, suffixes) -> tuple[set, set]:
    """(plain names, action names) of graph names, an action's hidden entities taken as the action."""
    actions = {n.split("/_action/")[0] for n in names if n.rsplit("/_action/", 1)[-1] in suffixes
               and "/_action/" in n}
    return {n for n in names if "/_action/" not in n}, actions


def graph_entities(node, name: str, ns: str) -> dict:
    """What the live graph says one node does, by kind (the same calls generate_policy makes)."""
    names = lambda f: {t[0] for t in f(name, ns)}  # noqa: E731
    pubs, served_topics = _split_actions(names(node.get_publisher_names_and_types_by_node), ACTION_TOPICS)
    subs, called_topics = _split_actions(names(node.get_subscriber_names_and_types_by_node), ACTION_TOPICS)
    replies, served = _split_actions(names(node.get_service_names_and_types_by_node), ACTION_SERVICES)
    requests, called = _split_actions(names(node.get_client_names_and_types_by_node), ACTION_SERVICES)
    return {"publish": pubs, "subscribe": subs, "reply": replies, "request": requests,
            "execute": served | served_topics, "call": called | called_topics}


def ungranted(entities: dict, grants: dict | None) -> list[str]:
    """Each entity the grants do not cover (fnmatch patterns, as SROS2's), as 'kind name'."""
    if grants is None:
        return ["no profile"]
    return sorted(f"{kind} {name}" for kind, names in entities.items() for name in names
                  if not any(fnmatch.fnmatchcase(name, p) for p in grants[kind]))


def test_the_check_itself_finds_an_ungranted_entity():
    grants = _profiles()[("/", "runout_reference")]
    ok = {"publish": {"/spindle/runout_reference", "/rosout"}, "subscribe": set(), "reply": set(),
          "request": set(), "execute": set(), "call": set()}
    assert ungranted(ok, grants) == []
    assert ungranted({**ok, "publish": {"/spindle/command"}}, grants) == ["publish /spindle/command"]
    assert ungranted({**ok, "reply": {"/runout_reference/get_type_description"}}, grants) == []
    assert ungranted(ok, None) == ["no profile"]
    assert _split_actions({"/spindle/identify/_action/send_goal", "/x"}, ACTION_SERVICES) == (
        {"/x"}, {"/spindle/identify"})


def test_the_identify_action_is_granted_to_the_controller_to_serve():
    assert "/spindle/identify" in _profiles()[("/", "lqg_controller")]["execute"]


@pytest.mark.realtime   # it must see the controller's short-lived parameter client to the plant: timing-dependent
def test_every_node_of_the_launched_graph_does_only_what_its_enclave_grants():
    """The cutting graph (with the corrector and machine_frames) as launched, one process per node, each
    node's publishers, subscriptions, services and clients (rclpy's graph introspection) against its
    profile."""
    from dataclasses import replace

    from planer_bringup.graph_runner import NodeSpec, _Graph
    from planer_bringup.graph_specs import cutting_graph_nodes

    specs = [replace(s, parameters={k: v for k, v in s.parameters.items() if k != "watchdog_clock"})
             for s in cutting_graph_nodes(corrector=True)]       # the controller's default: the plant's clock
    specs.append(NodeSpec("planer_bringup", "machine_frames", "planer_bringup.machine_frames_node:MachineFramesNode",
                          {}, specs[0].params_files))
    expected = {s.executable for s in specs}
    g = _Graph(specs, processes=True, progress=False, light=True)
    try:
        obs = g.obs_node
        seen = lambda: {n for n, ns in obs.get_node_names_and_namespaces()}  # noqa: E731
        g.spin_until(lambda: expected <= seen(), "every node on the graph", 120, quiet=True)
        g.spin_until(lambda: obs.get_client_names_and_types_by_node("lqg_controller", "/"),
                     "the controller asking the plant for its mode", 60, quiet=True)
        t_end = __import__("time").monotonic() + 3.0              # entities made on discovery settle
        g.spin_until(lambda: __import__("time").monotonic() > t_end, "settling", 10, quiet=True)
        profiles = _profiles()
        problems = {}
        # Only this graph's nodes are judged: a node of an earlier run on the domain (its participant lingers
        # until its lease ends) is not the launch's, nor is the parameter client the controller makes for
        # it when it saw it publish samples.
        others = {n for n, ns in obs.get_node_names_and_namespaces()} - expected
        for name, ns in obs.get_node_names_and_namespaces():
            if name not in expected or ns != "/":
                continue
            entities = graph_entities(obs, name, ns)
            entities["request"] = {r for r in entities["request"]
                                   if not any(r.startswith(f"/{o}/") for o in others)}
            if bad := ungranted(entities, profiles.get((ns, name))):
                problems[f"{ns.rstrip('/')}/{name}"] = bad
        assert not problems, f"not granted by {POLICY.name}: {problems}"
        assert expected <= seen()
    finally:
        g.close()
