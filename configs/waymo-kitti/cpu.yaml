# Waymo -> KITTI: settings that fit a 2-core CPU (about an hour on a few hundred frames; the
# numbers are far below the paper's). The paper's settings: configs/waymo-kitti/paper.yaml.
#   wlst compare --config configs/waymo-kitti/cpu.yaml --source data/waymo --target data/kitti --out runs/waymo-kitti-cpu
# Missing keys take the defaults of wlst.selftrain.methods.ExperimentConfig; --set KEY=VALUE
# overrides any key; the effective config is the run's config.json.
task: "Waymo -> KITTI"
task_settings: waymo-kitti   # the per-task table applied before --set (wlst.selftrain.task_settings)
data:
  source_format: waymo
  target_format: kitti
  target_protocol: kitti
  max_source_frames: 300
  max_target_frames: 300
  max_val_frames: 150
detector:
  arch: pointpillars
  pointpillars:   # PointPillarsConfig.small(): front 51.2 m x +-25.6 m (the KITTI camera view), 0.32 m pillars
    pillars: {point_range: [0.0, -25.6, -2.0, 51.2, 25.6, 4.0], pillar_size: [0.32, 0.32]}
    refine: {}
pretrain:
  epochs: 8
  batch_size: 2
  bf16: null
ros_range: [0.7, 0.95]
st3d: {pos_thresh: 0.6, neg_thresh: 0.25}   # REFERENCE.md: ST3D's triplet thresholds of this task
autolabeler:
  num_points: 256
  num_mask_points: 128
  train: {object_scale_range: [0.7, 0.95], seg_epochs: 4, box_epochs: 12, batch_size: 64}
  finetune: {batch_size: 64}
selftrain:
  epochs: 6
  update_every: 2
  batch_size: 2
  cda_epochs: [2, 4]
  autolabeler_seg_epochs: 2
  autolabeler_box_epochs: 5
