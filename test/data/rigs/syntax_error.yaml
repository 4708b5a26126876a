# Invalid: not parseable YAML (unclosed flow sequence).
world_frame: world
cameras: [
  - name: left
pairs: [[left, right]
