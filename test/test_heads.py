"""Two heads on one domain (/top, /bottom): each closes its own loop; a rogue in /top is refused there and unseen
by /bottom.  The names are relative (planer_tools.contract), so a namespace moves a whole head."""
import pytest
from rclpy.parameter import Parameter

from planer_bringup import heads
from planer_bringup.scenarios import appendix_b_model
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode
from spindle_control.controller_io import Mode
from spindle_control.lqg_controller_node import LqgControllerNode

pytestmark = pytest.mark.graph


def test_two_heads_as_processes_identify_and_track_each_their_own_loop():
    """planer-machine cutting --processes --heads top,bottom (a 2 s sweep to keep it short)."""
    out = heads.run_heads(["top", "bottom"], processes=True, sweep_duration_s=2.0, track_s=2.0)
    assert list(out["heads"]) == ["top", "bottom"]
    for name, h in out["heads"].items():
        me = f"/{name}/lqg_controller"
        assert h["nodes"] == [f"/{name}/spindle_plant", f"/{name}/runout_reference", me]
        assert h["identification"]["success"] and h["identification"]["fit_pct"] > 90.0, h["identification"]
        assert h["tracking"] and h["reference_revision"] == 1 and h["rms_tracking_error_um"] < 2.0, h
        # the one-commander lock per namespace: each driver obeys its own controller, the only sender it sees
        assert h["driver_commander"] == me and h["rival_commanders"] == []
        assert h["sample_commanders"] == [me] and h["command_senders"] == [me]


@pytest.mark.unit
def test_parse_heads_names_the_bad_head():
    assert heads.parse_heads("top,bottom") == ["top", "bottom"]
    for text, what in (("top,2nd", "'2nd' is not a ROS name"), ("top,top", "each head once"),
                       ("top,", "'' is not a ROS name"), ("/top", "'/top' is not a ROS name")):
        with pytest.raises(ValueError, match=what):
            heads.parse_heads(text)


def _head(ros_context, ns):
    plant = SpindlePlantNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter("rpm", value=1000.0), Parameter("surface_revs", value=0)])
    ctl = LqgControllerNode(context=ros_context, namespace=ns, parameter_overrides=[Parameter("rpm", value=1000.0)])
    ctl.controller.set_model(appendix_b_model())
    return plant, ctl


def test_a_rogue_in_top_is_refused_by_tops_driver_and_unseen_by_bottoms(ros_context, spin_nodes, wait_for):
    top_plant, top_ctl = _head(ros_context, "/top")
    bottom_plant, bottom_ctl = _head(ros_context, "/bottom")
    spin_nodes(top_plant, top_ctl)
    spin_nodes(bottom_plant, bottom_ctl)
    for plant, ctl in ((top_plant, top_ctl), (bottom_plant, bottom_ctl)):
        wait_for(lambda p=plant, c=ctl: p.lock.locked == c.name and p.samples_published > 500, timeout_s=60,
                 what=f"{ctl.name} in charge")
    assert top_ctl.name == "/top/lqg_controller" and bottom_ctl.name == "/bottom/lqg_controller"
    rogue = ZeroControllerNode(context=ros_context, namespace="/top")
    spin_nodes(rogue)
    wait_for(lambda: top_plant.lock.refused.get("/top/zero_controller", 0) > 200, timeout_s=60,
             what="/top's driver refusing the rogue")
    wait_for(lambda: top_ctl.rivals == ["/top/zero_controller"], what="/top's controller reporting the rival")
    start = bottom_plant.samples_published
    wait_for(lambda: bottom_plant.samples_published > start + 500, timeout_s=60, what="/bottom running on")
    assert top_plant.lock.locked == "/top/lqg_controller" and top_plant.lock.handovers == 0
    assert set(top_plant.lock.refused) == {"/top/zero_controller"}
    assert bottom_plant.lock.locked == "/bottom/lqg_controller" and bottom_plant.lock.refused_total == 0
    assert bottom_ctl.rivals == [] and bottom_ctl.driver_commander == "/bottom/lqg_controller"
    assert top_ctl.driver_commander == "/top/lqg_controller"
    assert top_ctl.controller.status().mode is Mode.TRACKING and bottom_ctl.controller.status().mode is Mode.TRACKING


@pytest.mark.unit
def test_heads_needs_cutting_through_the_graph(capsys):
    from planer_bringup import machine_cli
    for argv, what in ((["cutting", "--heads", "top,bottom"], "--heads runs cutting through the graph"),
                       (["tracking", "--processes", "--heads", "top"], "--heads runs cutting through the graph"),
                       (["cutting", "--processes", "--heads", "top,top"], "each head once"),
                       (["cutting", "--processes", "--rpm", "4000", "--heads", "top"], "--heads runs at 1000 rpm")):
        assert machine_cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("planer-machine: ") and what in err and len(err.splitlines()) == 1, err
