# The DPS camera set up for feeds of about 1 m/s and more (vision_ps.camera_setup's "roi128-110fps"): the
# same Guppy PRO F-125 reading a 128-row region of interest (up to 114.8 fps; 256 rows stop at 81.2 fps,
# 83.3 fps are needed at 1 m/s with a frame every 12 mm), the light a 20 us LED strobe at 10x overdrive
# inside a 100 us shutter (blur 20 um at 1 m/s, 33 um at 1.67 m/s), 14 dB gain for the light of 0.2 ms
# continuous. Use it instead of camera.yaml:
#   --params-file .../table_8_7_machine.yaml --params-file .../camera_fast.yaml
/**:
  ros__parameters:
    height_px: 128                 # image rows: the camera renders them, the pipeline expects them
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
    exposure_s: 0.0001             # shutter window around the strobe
    strobe_us: 20.0
    strobe_overdrive: 10.0
    gain_db: 14.0                  # 20 log10(1 ms / (20 us x 10))
