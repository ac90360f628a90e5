config:
  name: obstacle_gradient
  model: obstacle
  loss: mse
  lr: 0.0001
  weight_decay: 0.01
  epochs: 30
  seed: 1260898305
  accelerator: cpu
  devices: 1
  strategy: auto
  precision: 32-true
  deterministic: true
  enable_progress_bar: false
  log_every_n_steps: 10
  monitor: val/avg_score
  monitor_mode: max
  experiment: waypoint_predictor
  csv_dir: reports/training
  obstacle:
    d_model: 64
    heads: 4
    ff: 128
    dropout: 0.1
    layers: 2
    rows_per_token: 1
    conv_kernel: 5
    attention_band: null
    attention_dropout: 0.0
    context_channels: 0
  depth:
    depth_size: 64
    channels:
    - 16
    - 32
    - 64
    - 64
    d_model: 64
    heads: 4
    ff: 128
    dropout: 0.3
    layers: 2
    neighbor: 1
    heatmap_offset: 5
  data:
    input: gradient
    mask: input
    batch_size: 32
    num_workers: 0
    rotate: false
    max_depth: 10.0
    depth_size: 64
    panorama_root: .
    cache_depth: true
    context: none
  decode:
    k: 5
    nms_rows: 5
    nms_cols: 7
    min_prob: 0.0
    include_first: true
    tie_tol: 0.0001
    min_score: null
    min_score_rel: 0.0
    k_min: 1
    mask_radius: 0.0
