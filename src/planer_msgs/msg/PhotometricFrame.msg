# One camera frame for dynamic photometric stereo (thesis chapter 4), triggered at a feed-encoder position.
sensor_msgs/Image image          # mono8 or mono16 (12-bit data); columns along the feed direction x
uint64 frame_index               # [-] camera frame counter
uint8 light_index                # [-] which collimated light was on (0, 1, 2)
float64 light_azimuth_deg        # [deg] light azimuth, measured from image +x (increasing column)
float64 light_zenith_deg         # [deg] light zenith angle from the surface normal
int64 feed_encoder_count         # [counts] FeedSample.position_counts latched at the hardware trigger
float64 exposure_s               # [s] exposure time
float64 px_per_mm                # [px/mm] spatial resolution on the workpiece
