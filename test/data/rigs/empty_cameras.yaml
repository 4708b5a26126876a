# Invalid: an empty camera list.
world_frame: world
cameras: []
pairs: []
