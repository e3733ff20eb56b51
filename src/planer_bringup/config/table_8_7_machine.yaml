# The Table 8.7 machine: the four-knife cutterhead of 120 mm diameter (sections 8.3, 8.4).
# Start each node with --params-file <share>/planer_bringup/config/table_8_7_machine.yaml; the
# run's own settings (speed, feed, seed) go on the command line after it (-p name:=value wins).
/**:
  ros__parameters:
    # encoder count (of 2000 per revolution) at which each knife is lowest: plant, pipeline,
    # runout_reference, runout_corrector and lqg_controller (the knife count) read this one list
    knife_positions_counts: [60, 560, 1060, 1560]
    knife_radius_mm: 60.0            # nominal cutting radius: camera heights, mark curvature (eq. 3.25)
/**/spindle_plant:   # in any namespace (one head of several under /top)
  ros__parameters:
    # the simulated knives' true radii: 60 mm + Table 8.7's static run-outs 0, -12, -2, +1 um
    # (a real driver has no such parameter; the run-outs are what the dial gauge measures)
    knife_radii_mm: [60.0, 59.988, 59.998, 60.001]
