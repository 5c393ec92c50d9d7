# The values of configs/paper.yaml as written before the configuration had sub-sections (the old layout).
image:
  working_width: 640
  working_height: 480
  fruit_diameter_px: 40.0
  estimate_fruit_diameter: false
  estimate_radius_range: [0.3, 5.0]
  estimate_min_fruit: 3
  estimate_steps: 1
  fruit_aspect: 1.0
  estimate_fruit_aspect: false
  aspect_tolerance: 1.1
  aspect_steps: 2

features:
  window: 40
  stride: 4
  colour_window: 16
  coarseness_max_k: 5
  directionality_bins: 16
  edge_threshold: 12.0
  line_distance: 4
  regularity_subwindows: 2
  contrast_power: 0.25
  coarseness_temperature: 0.003
  edge_softness: 0.25
  illumination_norm: none

classifiers:
  knn_k: 5
  knn_soft_temperature: 0.05
  knn_soft: false
  knn_grid_step: 2
  bayes_var_smoothing: 1.0e-9
  bp_hidden: 7
  bp_epochs: 300
  bp_lr: 0.01
  svm_c: 1.0
  svm_epochs: 500
  svm_loss: squared_hinge
  fusion: or
  vote_min: 2
  fusion_hidden: 4
  fusion_epochs: 300
  fusion_lr: 0.05
  probability_threshold: 0.5

recognition:
  dilation_radius_px: 10.0
  hough_radius_min_px: 15.0
  hough_radius_max_px: 25.0
  hough_sensitivity: 0.97
  merge_distance_px: 15.0
  cluster_distance_px: 40.0
  link_distance_px: 44.0
  missed_fraction: 0.25
  iou_threshold: 0.5
  mask_morphology: close
  closing_radius_px: 3.0
  min_blob_fraction: 0.1
  fill_holes: false
  circle_method: image
  radius_widen: 1.25
  min_new_fraction: 0.4
  min_support: 0.25
  min_fill: 0.9
  hough_candidates: true
  label_source: circle
  cluster_label_source: union
  label_reach: 1.5
  image_radius_min_px: 9.0
  image_radius_max_px: 30.0
  image_blur_sigma_px: 1.5
  image_canny_high: 80.0
  image_circularity: 0.3
  image_min_fill: 0.6
  image_nms: 0.7
  scored_merge: false
  image_mask_weight: 0.0
  image_fine_radius_max_px: 15.0
  image_fine_circularity: 0.6
  image_fine_blur_sigma_px: 1.0
  image_blob_scales: 8
  image_blob_rim_share: 0.7
  image_blob_rim_drop: 8.0
  head_flips: 4
  head_scales: [0.87, 1.15]
  head_group: 0.1
  candidate_scorer: true
  small_fruit_pass: 0.0
  small_fruit_keep: 0.75
  small_fruit_min_score: 0.9

stereo:
  baseline_mm: 200.0
  focal_length_mm: 6.0
  pixel_size_um: 3.75
  sensor_width: 1280
  sensor_height: 960
  board_pattern: [11, 8]
  board_views: 15
  square_mm: 25.0
  ncc_threshold: 0.6
  min_depth_mm: 300.0
  max_depth_mm: 2000.0
  row_tolerance_px: 2
  subpixel: true
  match_channel: r_minus_g
  min_calibration_views: 3
  rectify_alpha: 0.0
  match_blur_sigma_px: 4.0
  ordering_constraint: false
  size_prior: true
  fruit_diameter_range_mm: [25.0, 40.0]
  fruit_fallback: true
  max_mean_difference: 0.06
  consistency_px: 5
  radius_tolerance: 0.25

training:
  patch_size: 40
  fruit_patches: 150
  background_patches: 150
  background_max_overlap: 0.05
  fruit_window: box
  near_miss_share: 0.0
  near_miss_distance_px: [2.0, 8.0]
  hard_negatives: 150
  heldout_fraction: 0.25
  seed: 0
  finetune_epochs: 0
  finetune_lr: 0.01

synthetic:
  fruit_diameter_mm: 30.0
  depth_range_mm: [400.0, 1500.0]
  camera_rotation_deg: 0.0
  distortion_k1: 0.0
  distortion_p1: 0.0
  depth_shape: [1.3, 3.0]
  min_fruit: 3
  max_fruit: 12
  bunch_size_weights: [0.3, 0.3, 0.15, 0.12, 0.08, 0.05]
  canopy_leaves: 70
  blur_sigma_px: 0.6
  noise_std: 0.008
