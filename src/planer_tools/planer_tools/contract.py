"""The topic contract of the planing machine: names and QoS, in one place for every node and driver.

A hardware driver that replaces plant_sim must publish the same topics with these profiles
(README "Driver boundary"). Subscribers may use best effort on reliable publishers (compatible);
the reverse is not, so publishers stay reliable.

Names are relative: a node started under a namespace (``-r __ns:=/top``, launch's PushRosNamespace) uses
``/top/spindle/sample`` and so on, so several heads or machines share one domain.  The global ones stay
absolute by ROS convention: ``/clock``, ``/diagnostics`` (and ``/rosout``, ``/tf_static``).
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SPINDLE_SAMPLE = "spindle/sample"          # planer_msgs/SpindleSample, every control period
ACTUATOR_COMMAND = "spindle/command"       # planer_msgs/ActuatorCommand, one per sample
FEED_SAMPLE = "feed/sample"                # planer_msgs/FeedSample
GROUND_TRUTH_PROFILE = "surface/ground_truth"  # planer_msgs/SurfaceProfile, simulation only
GROUND_TRUTH_QUALITY = "surface/ground_truth_quality"  # planer_msgs/SurfaceQuality of it, exact (ECAT), sim. only
RUNOUT_REFERENCE = "spindle/runout_reference"  # planer_msgs/RunoutReference
CONTROLLER_STATUS = "spindle/controller_status"  # planer_msgs/ControllerStatus
MEASURED_PROFILE = "surface/measured"      # planer_msgs/SurfaceProfile from the vision pipeline
SURFACE_QUALITY = "surface/quality"        # planer_msgs/SurfaceQuality
PHOTOMETRIC_FRAME = "camera/frame"         # planer_msgs/PhotometricFrame
CAMERA_IMAGE = "camera/image_raw"          # sensor_msgs/Image, each frame's image as in PhotometricFrame
CAMERA_INFO = "camera/camera_info"         # sensor_msgs/CameraInfo, the camera model, same header as the image
CLOCK = "/clock"                            # rosgraph_msgs/Clock, plant time (simulation), for use_sim_time
DEFECT_DIAGNOSIS = "surface/diagnosis"     # planer_msgs/DefectDiagnosis
IDENTIFY_ACTION = "spindle/identify"       # planer_msgs/action/Identify, served by lqg_controller
DIAGNOSTICS = "/diagnostics"                # diagnostic_msgs/DiagnosticArray

# Control-loop streams: reliable so lock-step never loses a sample; 1000 deep so that a controller
# late by up to 1 s (1 kHz) still gets every sample in order and catches up (estimator update for
# each, an answer for the newest) instead of seeing a gap.
CONTROL_STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
# Latched state: the last reference/profile reaches nodes that (re)start later.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Ground-truth surface blocks: the camera stitches every one (a lost block is a gap in the wood it
# renders), so a busy subscriber queues them instead of losing them; late joiners get the recent ones.
GROUND_TRUTH_STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Results consumers may sample (profiles, qualities, status).
RESULTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
# Camera frames (PhotometricFrame, megabytes each): reliable so a pair is never torn by a lost
# frame on the wire, shallow so a slow pipeline drops old frames (counted as missing partners)
# instead of queueing seconds of images.
SENSOR_FRAMES = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=4, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)

# /clock: only the newest time matters; reliable so that reliable and best-effort subscribers (rclpy's time
# source is best effort, depth 1) both match.
CLOCK_STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


def with_depth(profile: QoSProfile, depth: int) -> QoSProfile:
    """The same QoS with another history depth: a recorder of a 1 kHz stream needs a reader queue that
    holds what arrives while it is busy (the publisher's keep-last-10 is about freshness, not loss)."""
    return QoSProfile(history=profile.history, depth=int(depth), reliability=profile.reliability,
                      durability=profile.durability)


def absolute(name: str, namespace: str = "/") -> str:
    """A contract name fully qualified under ``namespace`` (``/top``): what bags, bridges and the graph list."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def absolute_names(namespace: str = "/"):
    """Every topic name of the contract fully qualified under ``namespace``, as attributes (``.SPINDLE_SAMPLE``)."""
    from types import SimpleNamespace
    return SimpleNamespace(**{k: absolute(v, namespace) for k, v in globals().items()
                              if k.isupper() and isinstance(v, str)})
