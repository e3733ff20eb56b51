# Voltages for the vertical piezo actuator pair, answering exactly one SpindleSample.
uint64 sample_index              # [-] SpindleSample.sample_index this command answers (lock-step key)
builtin_interfaces/Time stamp    # [s] plant time of the answered sample (copied from it)
float64 voltage_b_v              # [V] actuator B, -150..150 (rated range); actuator frame, + = extends
float64 voltage_d_v              # [V] actuator D, -150..150 (rated range); actuator frame, + = extends
bool saturated                   # true if the controller clamped its demand to the rated range or slew limit
string commander                 # [-] fully qualified name of the sending node; the driver obeys one commander
