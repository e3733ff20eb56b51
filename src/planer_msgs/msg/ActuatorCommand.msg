# Voltages for the vertical piezo actuator pair, answering exactly one SpindleSample.
# With a command horizon the controller also sends what it would command for the next H samples if no
# newer command arrived (its own prediction, expecting the measurements): a driver whose next command
# is late applies the prediction for that sample instead of holding a stale voltage, so a missed deadline
# costs almost nothing. Empty arrays = no horizon (the driver holds, then falls to 0 V).
std_msgs/Header header           # stamp = the answered sample's (copied from it); frame_id "actuator"
uint64 sample_index              # [-] SpindleSample.sample_index this command answers (lock-step key)
float64 voltage_b_v              # [V] actuator B, -150..150 (rated range); actuator frame, + = extends
float64 voltage_d_v              # [V] actuator D, -150..150 (rated range); actuator frame, + = extends
bool saturated                   # true if the controller clamped its demand to the rated range or slew limit
string commander                 # [-] fully qualified name of the sending node; the driver obeys one commander
float64[] horizon_voltage_b_v     # [V] actuator B for samples sample_index+1 .. sample_index+H (empty = none)
float64[] horizon_voltage_d_v     # [V] actuator D, the same samples (same length as horizon_voltage_b_v)
float64 speed_rpm                # [rpm] the spindle speed the command and its horizon were computed for; 0 = unknown
