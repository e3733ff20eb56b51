# The Table 8.6 two-knife cutterhead (120 mm diameter, one knife 70 um proud).
# Start each node with --params-file <share>/planer_bringup/config/table_8_6_two_knife.yaml.
/**:
  ros__parameters:
    knife_positions_counts: [83, 1084]   # encoder count (of 2000) at which each knife is lowest
    knife_radius_mm: 60.0
/**/spindle_plant:   # in any namespace (one head of several under /top)
  ros__parameters:
    knife_radii_mm: [60.0, 60.07]        # the simulated knives: 60 mm + run-outs 0, +70 um
