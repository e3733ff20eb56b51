# A surface height profile along the workpiece (frame "workpiece", x = feed direction).
uint8 SOURCE_GROUND_TRUTH=0      # cut by the simulator (never mixed with a measurement)
uint8 SOURCE_MEASURED=1          # measured by the vision pipeline
std_msgs/Header header           # stamp = plant time when the profile was completed, frame_id "workpiece"
uint8 source                     # SOURCE_* constant
float64 sample_spacing_mm        # [mm] uniform spacing of heights
float64 start_position_mm        # [mm] workpiece x of heights[0]
float64[] heights                # [um] above the deepest point, or normalised (-1..1) when normalised is true
bool normalised                  # true if heights have no absolute scale
MachiningParameters params       # cutting conditions
