# Controller health and performance, about 10 Hz.
uint8 MODE_IDLE=0
uint8 MODE_IDENTIFYING=1
uint8 MODE_TRACKING=2
uint8 MODE_FAULT=3
std_msgs/Header header           # stamp = the last sample processed's; frame_id "cutterhead"
uint8 mode                       # MODE_* constant
float64 rms_tracking_error_um    # [um] rms of reference minus estimated cutterhead position over the last revolution
float64 vibration_amplitude_um   # [um] estimated once-per-revolution vibration amplitude, cutterhead
uint32 model_revision            # [-] plant model in use (+1 per identification)
uint32 gain_revision             # [-] LQG gains in use (+1 per re-design)
uint32 reference_revision        # [-] RunoutReference.revision in use
uint64 samples_processed         # [-] samples answered since start
uint64 saturation_count          # [-] commands clamped to range or slew limit
uint64 rejected_references       # [-] RunoutReference messages refused
uint64 watchdog_trips            # [-] times the input stopped and the output went to 0 V
string fault_reason              # empty unless mode is MODE_FAULT or a reference was just refused
float64 reference_offset_um      # [um] common offset of the knives' targets within the actuator reach, cutterhead, + = up
float64[] reference_clipped_um   # [um] per knife, cutterhead: the part of the run-out the reach clipped off (0 = fits)
float64 reference_residual_tir_um  # [um] knife TIR the placed reference leaves uncorrected, cutterhead
uint64 rearms                    # [-] stream faults (watchdog, gap, invalid run, timeout) left by the re-arm policy
string last_fault_reason         # latest fault's reason, kept after a re-arm (empty if none since start)
int64 index_acquired_sample      # [-] sample_index at which the controller itself saw the index go by; -1 = not yet
uint64 tracking_samples          # [-] samples answered in MODE_TRACKING since start
string[] rival_commanders        # [-] other nodes publishing on /spindle/command (a fault if the driver obeys one)
string driver_commander          # [-] whom the driver says it obeys (SpindleSample.commander of the latest sample)
