# Cuttermark statistics of one profile (thesis eq. 8.2).
std_msgs/Header header           # as the SurfaceProfile it was computed from
uint8 source                     # SurfaceProfile.SOURCE_* of that profile
float64[] mark_x_mm              # [mm] workpiece x of each mark's lowest point, in order along x
float64[] mark_width_mm          # [mm] distance between the two cusps bounding each mark
float64[] mark_height_um         # [um] mean bounding-cusp height above the mark's lowest point (normalised if flagged)
bool heights_normalised          # true if mark_height_um has no absolute scale
int16[] mark_knife               # [-] 0-based knife that cut each mark, -1 if unknown
uint32[] mark_revolution         # [-] 0-based revolution in which each mark was cut
float64 desired_pitch_mm         # [mm] feed per knife, v / (N n)
float64 width_sd_mm              # [mm] standard deviation of widths about desired_pitch_mm (eq. 8.2)
float64 rmax_um                  # [um] largest peak-to-valley height within the evaluated length
uint8[] visible_knives           # [-] 0-based knives leaving at least one mark
float64[] mark_left_mm           # [mm] workpiece x of each mark's left bounding cusp (left < right)
float64[] mark_right_mm          # [mm] workpiece x of each mark's right bounding cusp
float64[] mark_bottom_um         # [um] height of the cutting knife's own lowest point, on the scale and origin of the
                                 #      profile's heights (normalised if flagged); NaN where that point is hidden
