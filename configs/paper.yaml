# litchi_torch: the constants of Wang et al., Sensors 2017, 17, 2564 ("the paper"), with the section
# each comes from, and our choices where the paper is vague (see ../shared/docs/DESIGN.md section 4).
# Pixel values hold at the paper's working size, where a fruit is ~40 px across; they scale with
# image.fruit_diameter_px.

image:
  working_width: 640          # sec. 2.2: 1280x960 images resized to 640x480
  working_height: 480         # sec. 2.2
  fruit_diameter_px: 40.0     # sec. 2.3: average single-fruit diameter ~40 px at 640x480

features:
  window: 40                  # sec. 2.4.2: 40x40 sub-window / training patch
  stride: 4                   # ours: output stride of the feature map (speed; DESIGN.md sec. 3)
  coarseness_max_k: 5         # sec. 2.4.1 / Tamura 1978: scales 2^1..2^5 px
  directionality_bins: 16     # sec. 2.4.1 / Tamura 1978: n = 16
  edge_threshold: 12.0        # sec. 2.4.1 / Tamura 1978: t = 12 on 0..255
  line_distance: 4            # sec. 2.4.1 / Tamura 1978: d = 4
  regularity_subwindows: 2    # ours: 2x2 sub-windows of the 40x40 window (paper: not given)
  contrast_power: 0.25        # sec. 2.4.1 / Tamura 1978: n = 1/4
  illumination_norm: none     # sec. 5 (future work): none | grey_world | local_contrast

classifiers:
  knn_k: 5                    # sec. 2.4.2, eq. 4: cosine kNN, k not given (ours: 5)
  knn_soft_temperature: 0.05  # ours: soft, differentiable kNN option
  bp_hidden: 7                # sec. 2.4.2, eq. 5: J = 7 sigmoid hidden units
  bp_epochs: 300              # ours
  bp_lr: 0.05                 # ours
  svm_c: 1.0                  # sec. 2.4.2, eq. 6-9: hard margin; ours: soft margin with C
  svm_epochs: 500             # ours
  fusion: or                  # sec. 2.4.3: OR of the four label sets | vote | learned
  vote_min: 2                 # ours: majority vote needs 2 of 4
  probability_threshold: 0.5  # sec. 2.4.2: P(fruit|X) > P(non-fruit|X)

recognition:
  dilation_radius_px: 10.0    # sec. 2.4.3: 'disk' structuring element, size 10
  hough_radius_min_px: 15.0   # sec. 2.4.3: "30 to 50" read as diameters (DESIGN.md sec. 4)
  hough_radius_max_px: 25.0   # sec. 2.4.3
  hough_sensitivity: 0.97     # sec. 2.4.3: imfindcircles 'Sensitivity' 0.97
  merge_distance_px: 15.0     # sec. 2.4.3: circles closer than 15 px are the same fruit
  cluster_distance_px: 40.0   # sec. 2.3 / 2.4.4: centres closer than 40 px share a cluster
  missed_fraction: 0.25       # sec. 3.1: recognised part below 25% of the fruit = missed
  iou_threshold: 0.5          # ours: box-level metrics on real datasets

stereo:
  baseline_mm: 200.0          # sec. 2.1: 200 mm between the lens centres
  focal_length_mm: 6.0        # sec. 2.1: 6 mm lenses
  pixel_size_um: 3.75         # sec. 2.1: MV-VD120SC, 1280x960 CCD (3.75 um pixels)
  sensor_width: 1280          # sec. 2.1
  sensor_height: 960          # sec. 2.1
  board_pattern: [11, 8]      # sec. 2.1: calibration board of 11x8 corner points
  board_views: 15             # sec. 2.1: 15 poses
  square_mm: 25.0             # ours: the paper does not give the square size
  ncc_threshold: 0.6          # sec. 2.5.2: a match is accepted at NCC >= 0.6
  min_depth_mm: 300.0         # ours: search range; sets the largest disparity
  max_depth_mm: 2000.0        # ours: sets the smallest disparity
  row_tolerance_px: 2         # ours: sec. 2.5.2 epipolar constraint, with rectification slack
  subpixel: true              # ours: parabola fit of the NCC peak

training:
  patch_size: 40              # sec. 2.4.2: samples processed into 40x40 px
  fruit_patches: 150          # sec. 2.4.2: 150 mature fruit samples
  background_patches: 150     # sec. 2.4.2: background samples (count not given)
  heldout_fraction: 0.25      # ours: held-out patch split for the training report
  seed: 0                     # ours
  finetune_epochs: 0          # ours: end-to-end fine-tuning on whole images (0 = off)
  finetune_lr: 0.01           # ours

synthetic:
  fruit_diameter_mm: 30.0     # ours: litchi are ~25-35 mm across
  depth_range_mm: [400.0, 1500.0]  # ours: fruit 0.4-1.5 m from the cameras
  camera_rotation_deg: 0.0    # ours: extra rotation of the right camera (rectification matters)
  distortion_k1: 0.0          # ours
  distortion_p1: 0.0          # ours
