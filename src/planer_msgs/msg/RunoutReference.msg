# Per-knife run-out reference for the run-out compensation (thesis section 7.1, Tables 8.6-8.7).
# Transient-local: late joiners (a restarted controller) receive the last one.
uint8 SOURCE_STATIC=0            # measured statically (dial gauge / probe)
uint8 SOURCE_VISION=1            # corrected by the vision secondary loop
uint8 SHAPE_RECTANGULAR=0
uint8 SHAPE_TRAPEZOIDAL=1
std_msgs/Header header           # stamp = when the reference was issued (its node's clock); frame_id "cutterhead"
uint32 revision                  # [-] +1 for every new reference from the same source chain
uint8 source                     # SOURCE_* constant
float64[] runout_um              # [um] per knife, radial, relative to the reference knife (+ = knife proud)
uint16[] knife_position_counts   # [counts] encoder count (0..1999, from the index) at which each knife is lowest
uint8 reference_knife            # [-] 0-based index of the reference knife (its run-out is 0 by definition)
uint8 pulse_shape                # SHAPE_* constant
float64 pulse_width_fraction     # [-] pulse width as a fraction of the knife-passing period (0 < w <= 1)
float64 rise_time_s              # [s] trapezoid rise time (0 for rectangular)
float64 fall_time_s              # [s] trapezoid fall time (0 for rectangular)
string publisher                 # [-] fully qualified name of the issuing node (checked against the graph)
