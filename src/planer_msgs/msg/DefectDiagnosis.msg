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
