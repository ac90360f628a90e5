# One section per stage, plus the shared seed and embodiment. Every random choice derives
# from `seed`. Units: metres, degrees unless stated.
seed: 2026

embodiment:
  preset: r2r_ce          # r2r_ce | rxr_ce (vln-ce-evaluation.md §1.2)
  presets:
    r2r_ce:
      agent_height: 1.5
      agent_radius: 0.1
      camera_height: 1.25
      hfov: 90.0
      depth_width: 256
      depth_height: 256
      min_depth: 0.0
      max_depth: 10.0
      rgb_width: 224
      rgb_height: 224
      turn_angle: 15.0
      forward_step: 0.25
      allow_sliding: true
      max_climb: 0.2
      max_slope: 45.0
    rxr_ce:
      agent_height: 0.88
      agent_radius: 0.18
      camera_height: 0.88
      hfov: 79.0
      depth_width: 640
      depth_height: 480
      min_depth: 0.5
      max_depth: 5.0
      rgb_width: 640
      rgb_height: 480
      turn_angle: 30.0
      forward_step: 0.25
      allow_sliding: false
      max_climb: 0.2
      max_slope: 45.0

scenes:
  source: procedural      # procedural | meshes (a folder of real .glb/.gltf/.ply/.obj meshes)
  count: 30
  splits: {train: 0.8, val_unseen: 0.2}
  procedural: {}
  meshes:
    dir: ../shared/data/meshes
    pattern: "*.glb"
    up_axis: z            # MP3D/HM3D habitat .glb are y-up: set y; Gazebo/raw MP3D .obj are z-up
    scale: 1.0
    splits_by_scene: {}

navigability:
  cell_size: 0.05
  max_layers: 4
  min_component_area: 4.0
  require_ceiling: true
  nthreads: 0
