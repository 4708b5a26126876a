# Invalid: the document is a list, not a mapping.
- world_frame: world
- cameras: []
