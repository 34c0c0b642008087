# Waymo -> nuScenes: settings that fit a 2-core CPU (about an hour on a few hundred frames; the
# numbers are far below the paper's). The paper's settings: configs/waymo-nuscenes/paper.yaml.
#   wlst compare --config configs/waymo-nuscenes/cpu.yaml --source data/waymo --target data/nuscenes --out runs/waymo-nuscenes-cpu
# Missing keys take the defaults of wlst.selftrain.methods.ExperimentConfig; --set KEY=VALUE
# overrides any key; the effective config is the run's config.json.
task: "Waymo -> nuScenes"
task_settings: waymo-nuscenes   # the per-task table applied before --set (wlst.selftrain.task_settings)
data:
  source_format: waymo
  target_format: nuscenes
  target_protocol: ring
  max_source_frames: 300
  max_target_frames: 300
  max_val_frames: 150
detector:
  arch: pointpillars
  pointpillars:   # PointPillarsConfig.ring(): the 360-degree range for the ring-view target, 0.47 m pillars (a 320 x 320 grid)
    pillars: {point_range: [-75.2, -75.2, -2.0, 75.2, 75.2, 4.0], pillar_size: [0.47, 0.47]}
    refine: {}
pretrain:
  epochs: 8
  batch_size: 2
  bf16: null
ros_range: [0.85, 1.05]
st3d: {pos_thresh: 0.5, neg_thresh: 0.15}   # REFERENCE.md: ST3D's triplet thresholds of this task
autolabeler:
  num_points: 256
  num_mask_points: 128
  train: {object_scale_range: [0.85, 1.05], seg_epochs: 4, box_epochs: 12, batch_size: 64}
  finetune: {batch_size: 64}
selftrain:
  epochs: 6
  update_every: 2
  batch_size: 2
  cda_epochs: [2, 4]
  autolabeler_seg_epochs: 2
  autolabeler_box_epochs: 5
