# Waymo -> nuScenes: the WLST paper's settings (its appendix), meant for a GPU.
#   wlst compare --config configs/waymo-nuscenes/paper.yaml --source data/waymo --target data/nuscenes --out runs/waymo-nuscenes
# Detector pre-training 50 epochs, autolabeler 100 + 100 epochs at 2048 / 1024 points,
# re-training 50 epochs with pseudo-label updates every 5, Adam(W) one-cycle at 1e-3, the
# paper's detector range [-75.2, 75.2] m in x and y, [-2, 4] m in z (PointPillarsConfig.full()),
# bfloat16 autocast where it is fast (CUDA, or a CPU with AVX512-BF16 / AMX).
# Missing keys take the defaults of wlst.selftrain.methods.ExperimentConfig; --set KEY=VALUE
# overrides any key; the effective config is the run's config.json.
task: "Waymo -> nuScenes"
task_settings: waymo-nuscenes   # the per-task table applied before --set (wlst.selftrain.task_settings)
data:
  source_format: waymo
  target_format: nuscenes
  target_protocol: ring
  nuscenes_version: v1.0-trainval   # devkit tables when there is no info JSON
detector:
  arch: pointpillars
  pointpillars:
    pillars: {point_range: [-75.2, -75.2, -2.0, 75.2, 75.2, 4.0], pillar_size: [0.2, 0.2], out_channels: 64}
    backbone: {layer_nums: [3, 5, 5], layer_strides: [2, 2, 2], num_filters: [64, 128, 256],
               upsample_strides: [1, 2, 4], num_upsample_filters: [128, 128, 128]}
    post: {max_detections: 300}
    refine: {}
  centerpillars:
    pillars: {point_range: [-75.2, -75.2, -2.0, 75.2, 75.2, 4.0], pillar_size: [0.2, 0.2], out_channels: 64}
    backbone: {layer_nums: [3, 5, 5], layer_strides: [2, 2, 2], num_filters: [64, 128, 256],
               upsample_strides: [1, 2, 4], num_upsample_filters: [128, 128, 128]}
    post: {nms_iou: 0.1, max_detections: 300}
pretrain:
  epochs: 50
  batch_size: 4
  lr: 0.001
  bf16: null
ros_range: [0.85, 1.05]   # REFERENCE.md: random object scaling of this task
st3d: {pos_thresh: 0.5, neg_thresh: 0.15}   # REFERENCE.md: ST3D's triplet thresholds of this task
autolabeler:
  num_points: 2048
  num_mask_points: 1024
  train: {object_scale_range: [0.85, 1.05], seg_epochs: 100, box_epochs: 100}
selftrain:
  epochs: 50
  update_every: 5
  lr: 0.001
  batch_size: 4
  freeze_batchnorm: false   # the release trains its batch norms in training mode (batches of 4 per GPU)
