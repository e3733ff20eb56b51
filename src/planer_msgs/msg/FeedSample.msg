# Feed table state from its own linear encoder. Frame: "workpiece" x axis, + = feed direction.
std_msgs/Header header           # stamp = acquisition time (plant time in lock-step); frame_id "workpiece"
uint64 sample_index              # [-] SpindleSample.sample_index taken at the same instant
int64 position_counts            # [counts] table encoder count since start
float64 position_mm              # [mm] table position since start, feed direction
float64 speed_mm_s               # [mm/s] table speed, feed direction
float64 mm_per_count             # [mm/count] table encoder resolution
