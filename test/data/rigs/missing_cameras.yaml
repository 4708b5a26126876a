# Invalid: no cameras key.
world_frame: world
pairs: [[left, right]]
