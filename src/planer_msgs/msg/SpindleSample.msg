# One control-period sample of the active spindle, published by plant_sim/spindle_plant or a hardware driver.
# Frames: "sensor" = the two eddy-current probes mounted 45 deg from the actuator axes (thesis eq. 6.1);
# "encoder" = spindle angle measured from the index pulse, positive in the direction of rotation.
# Where the voltages applied over the period this sample closes came from (applied_source):
uint8 APPLIED_FRESH=0            # the command answering the previous sample, in time
uint8 APPLIED_PREDICTED=1        # that command was late: the newest command's horizon entry for that sample
uint8 APPLIED_HELD=2             # late and no horizon covers it: the last voltage held (at most a few periods)
uint8 APPLIED_ZERO=3             # no usable command: 0 V, reached through the slew limit (a driver watchdog trip)
std_msgs/Header header           # stamp = acquisition time (plant time in lock-step); frame_id "sensor"
uint64 sample_index              # [-] control-period index, 0 at start, +1 every sample (the plant's time base)
float64 period_s                 # [s] control period this sample closes (1e-3 at 1 kHz)
uint16 encoder_count             # [counts] 0..1999 within the revolution, 2000 counts/rev; from index once index_seen
uint32 revolution                # [rev] index pulses seen so far (0 before the first index)
bool index_seen                  # true once the index pulse has been seen: encoder_count and angle_rad are absolute
float64 angle_rad                # [rad] encoder angle 0..2*pi from the index pulse; NaN while index_seen is false
float64 eddy_a_um                # [um] eddy-current probe A, sensor frame, front bearing, + = gap closing
float64 eddy_b_um                # [um] eddy-current probe B, sensor frame, front bearing, + = gap closing
# Probe oversampling (optional, for identifying what happens between the samples): probes A and B read at the
# end of each of N equal parts of the period this sample closes, oldest first; the last equals eddy_a_um /
# eddy_b_um. Empty when the driver does not oversample its probes.
float64[] eddy_a_sub_um          # [um] probe A at t - (N-1-j) period_s / N, j = 0..N-1
float64[] eddy_b_sub_um          # [um] probe B, the same instants
float64 spindle_speed_rpm        # [rpm] spindle speed from the encoder
float64 applied_voltage_b_v      # [V] actuator B as the driver applied it over the period this sample closes
float64 applied_voltage_d_v      # [V] actuator D, the same
uint8 applied_source             # APPLIED_* constant: fresh, predicted, held or zero
int64 applied_command_index      # [-] sample_index of the command the applied voltages came from (-1 = none)
string commander                 # [-] the node whose commands the driver obeys ('' = none locked yet)
