# The DPS camera as the cutting scenarios set it up: 256 rows of 12 bits, its axis 150 mm
# downstream of the cutterhead axis. Combine with a cutterhead file:
#   --params-file .../table_8_7_machine.yaml --params-file .../camera.yaml
/**:
  ros__parameters:
    height_px: 256                 # image rows: the camera renders them, the pipeline expects them; the Guppy
                                   # PRO F-125 reads 256 rows at up to 81.2 fps (128: 114.8), which dps_camera
                                   # checks against its fps (vision_ps.camera_setup)
    cutterhead_offset_mm: 150.0    # camera axis downstream of the cutterhead axis (registration)
/**/dps_camera:   # in any namespace
  ros__parameters:
    bits: 12
