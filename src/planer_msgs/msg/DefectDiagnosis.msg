# Vibration-defect diagnosis of a surface profile (thesis chapter 5).
std_msgs/Header header           # as the SurfaceProfile diagnosed
string vibration_class           # "none", "once_per_rev", "twice_per_rev" or "once_per_two_revs"
float64 oscillations_per_rev     # [1/rev] vibration frequency per spindle revolution (eq. 5.5-5.8)
float64 amplitude_um             # [um] vibration amplitude, cutterhead
float64[9] pca_coefficients      # [-] 3x3 absolute principal-component coefficients, row-major (upper, lower, mean)
float64[] runout_um              # [um] per-knife run-out, radial at the knife tip, + = proud (cuts deeper), relative to the
                                 #      knife that cuts shallowest (0); knife k = k-th mark slot from the profile's first
                                 #      complete mark (a profile cannot tell which knife is "knife 1"); NaN = no marks
float64 confidence               # [-] 0..1
string[] notes                   # human-readable caveats (e.g. cases that cannot be separated)
# What the diagnosis was conditioned on (the graph's knowledge of the knives and the spindle):
int64 runout_reference_revision  # [-] RunoutReference.revision used (the run-outs removed, or the one compensated);
                                 #      -1 = none
bool compensation_active         # [-] true: the controller was tracking that reference (effective run-out = run-out
                                 #      minus what it delivers: measured - reference + reference_clipped_um); false:
                                 #      run-outs uncompensated
string runout_source             # [-] where the removed run-outs came from ("RunoutReference revision N" or
                                 #      "measured run-outs (<the classifier's measured_runouts_source>)"); "" = none
float64 runout_error_um          # [um] stated bound of each knife's error in those run-outs (the instrument's); 0 = exact
float64[] removed_offset_um      # [um] per knife slot (as runout_um), the mark deepening removed before diagnosis
                                 #      (+ = the knife's mark deeper); empty = nothing removed
float64 surface_amplitude_um     # [um] once-per-revolution amplitude the surface shows, cutterhead; NaN = not fitted
float64 probe_amplitude_um       # [um] once-per-revolution amplitude from the probes, front bearing; NaN = none seen
string probe_source              # [-] "controller_status", "spindle_sample" or "" (no probe estimate)
float64 raw_confidence           # [-] 0..1 vote agreement before calibration (one tier lower where the probes
                                 #      contradict the diagnosis); confidence = its calibrated map
float64 detection_limit_um       # [um] smallest amplitude of the diagnosed rate (once per rev for "none") called a
                                 #      vibration: what runout_error_um can leave on the marks' fit (worst case) plus
                                 #      4 standard errors of the marks' scatter (camera noise), at least 0.5
