"""Dynamic photometric stereo: camera simulation, reconstruction and cuttermark measurement."""
