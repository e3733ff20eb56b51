# The DPS camera as the cutting scenarios set it up: 256 rows of 12 bits, its axis 150 mm
# downstream of the cutterhead axis. Combine with a cutterhead file:
#   --params-file .../table_8_7_machine.yaml --params-file .../camera.yaml
/**:
  ros__parameters:
    height_px: 256                 # image rows: the camera renders them, the pipeline expects them; the Guppy
                                   # PRO F-125 reads 256 rows at up to 81.2 fps (128: 114.8), which dps_camera
                                   # checks against its fps (vision_ps.camera_setup)
    cutterhead_offset_mm: 150.0    # camera axis downstream of the cutterhead axis (registration)
    # light_positions_mm: collimated (the nodes' default; a run setting may give it, a file setting wins over
    # those). A rig gives each light's x,y,z [mm] in the camera frame on the surface (origin where the optical
    # axis meets the surface, x along the columns, z towards the camera), ';' between lights 0, 1(, 2), e.g. 0.3 m
    # at zenith 80 deg, azimuths 0, 180, 150:
    #   light_positions_mm: "295.4423,0,52.0945;-295.4423,0,52.0945;-255.8606,147.7212,52.0945"
    # and dps_pipeline's flat1/flat2 (planer-flat) correct the irradiance; a moved light needs new positions and
    # new flats (docs/vision/flats.md).
/**/dps_camera:   # in any namespace
  ros__parameters:
    bits: 12
