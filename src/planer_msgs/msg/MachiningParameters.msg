# The cutting conditions a surface was produced with.
uint8 knife_count                # [-] knives on the cutterhead
float64[] knife_radii_mm         # [mm] cutting radius of each knife, knife 0 first
float64 spindle_speed_rpm        # [rpm]
float64 feed_speed_mm_s          # [mm/s]
float64 depth_of_cut_um          # [um] 0 = not modelled
