# The paper's Human3.6M protocol (Ma et al., BMVC 2021), as the official code
# (HowieMa/TransFusion-Pose) trains and tests it on H36M-Toolbox data. Read by
# transfusion_pose.datasets.parse_with_protocol for both train.py and evaluate.py: its values
# are defaults, explicit command-line flags win; a value the package does not implement
# (e.g. a non-zero rotation augmentation) is refused with an error naming it.
dataset: h36m
train_subjects: [1, 5, 6, 7, 8]
test_subjects: [9, 11]
# every 5th complete 4-view group in training, every 64th in test (official get_group)
train_every: 5
test_every: 64
# the official fusion pairs (cam_pair [[0, 2], [1, 3]])
pairs: [[cam1, cam3], [cam2, cam4]]
# 256 px crops from the GT root box (the records' center, scale * 200)
image_size: 256
# the official augmentation: none
augmentation: {scale_factor: 0.0, rotation_factor: 0.0, flip: false}
optimizer: adam
lr: 1.0e-3
epochs: 20
lr_decay_epochs: [10, 15]
lr_factor: 0.1
warmup_steps: 0
# world-frame GPE (the official ray input); the shipped model uses the pair frame instead
variant: fusion_gpe_world
# evaluation: triangulate with the official view rule (confidence > 0.85, stepping down by 0.05
# until two views remain; equal weights)
view_rule: official
