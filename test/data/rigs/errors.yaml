# What loading each rig fixture of this folder must give, read by both loaders' tests
# (test/core/test_rig.cpp RigFixtures, test/python/test_rig.py test_rig_fixtures): `valid` load;
# each of `errors` fails with a message naming the file (or for intrinsics files, that file), the
# camera (null: none) and the key, and containing every one of `words`. Every *.yaml here must be
# listed.
valid: [valid_two_cameras.yaml, calibration_urls.yaml]
errors:
  missing_cameras.yaml: {camera: null, key: cameras, words: [missing]}
  missing_world_frame.yaml: {camera: null, key: world_frame, words: [missing]}
  missing_pairs.yaml: {camera: null, key: pairs, words: [missing]}
  empty_cameras.yaml: {camera: null, key: cameras, words: []}
  not_a_map.yaml: {camera: null, key: cameras, words: [mapping]}
  syntax_error.yaml: {camera: null, key: null, words: [YAML, line]}
  missing_pose.yaml: {camera: right, key: pose, words: [missing]}
  missing_image_topic.yaml: {camera: left, key: image_topic, words: [missing]}
  missing_camera_matrix.yaml: {camera: left, key: camera_matrix, words: [missing]}
  unknown_pair_camera.yaml: {camera: middle, key: pairs, words: [unknown camera]}
  self_pair.yaml: {camera: left, key: pairs, words: [itself]}
  duplicate_pair.yaml: {camera: null, key: pairs, words: [duplicate pair]}
  bad_pair_shape.yaml: {camera: null, key: pairs, words: []}
  duplicate_names.yaml: {camera: left, key: name, words: [duplicate camera name]}
  camera_matrix_8_values.yaml: {camera: left, key: camera_matrix.data, words: ["8"]}
  camera_matrix_3x4.yaml: {camera: left, key: camera_matrix, words: [3x3]}
  distortion_count.yaml: {camera: left, key: distortion_coefficients, words: ["5", "4"]}
  rational_count.yaml: {camera: left, key: distortion_coefficients, words: ["8"]}
  unknown_distortion_model.yaml: {camera: left, key: distortion_model, words: [equidistant]}
  zero_focal_length.yaml: {camera: left, key: camera_matrix, words: [focal]}
  nan_focal_length.yaml: {camera: left, key: camera_matrix.data, words: [finite]}
  nonfinite_translation.yaml: {camera: left, key: pose.translation, words: [finite]}
  nonfinite_rotation.yaml: {camera: left, key: pose.rotation, words: [finite]}
  non_unit_quaternion.yaml: {camera: left, key: pose.rotation, words: [unit, norm 2]}
  translation_length.yaml: {camera: left, key: pose.translation, words: []}
  width_not_a_number.yaml: {camera: left, key: image_width, words: [integer]}
  missing_intrinsics_file.yaml: {camera: right, key: intrinsics, words: [does_not_exist.yaml]}
  bad_intrinsics_file.yaml:
    {camera: right, key: distortion_model, words: [no_distortion_model.yaml, missing]}
  unsupported_url.yaml: {camera: left, key: intrinsics, words: [unsupported URL scheme]}
  absurd_focal_length.yaml: {camera: left, key: camera_matrix, words: [implausible focal length]}
  absurd_distortion.yaml:
    {camera: left, key: distortion_coefficients, words: [implausible distortion]}
  absurd_image_size.yaml: {camera: left, key: image_width, words: [implausible image size]}
  absurd_translation.yaml: {camera: left, key: pose.translation, words: [implausible translation]}
  skewed_camera_matrix.yaml: {camera: left, key: camera_matrix, words: [skew]}
  intrinsics_directory.yaml: {camera: right, key: intrinsics, words: [calib, directory]}
  intrinsics_text_file.yaml:
    {camera: right, key: intrinsics, words: [not_calibration.txt, not a calibration mapping]}
