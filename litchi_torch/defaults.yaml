# litchi_torch: the constants of Wang et al., Sensors 2017, 17, 2564 ("the paper"), with the section
# each comes from, and our choices where the paper is vague ("ours").
# Pixel values hold at the paper's working size, where a fruit is ~40 px across; they scale with
# image.fruit_diameter_px.
# These are the packaged defaults (litchi_torch/defaults.yaml); configs/paper.yaml is the same file.

image:
  working_width: 640          # sec. 2.2: 1280x960 images resized to 640x480
  working_height: 480         # sec. 2.2
  fruit_diameter_px: 40.0     # sec. 2.3: average single-fruit diameter ~40 px at 640x480
  estimate_fruit_diameter: false  # ours: photographs at unknown distances; --fruit-diameter auto turns it on
  estimate_radius_range: [0.3, 5.0]  # ours: fruit 0.3-5x the expected size, close-ups included
  estimate_min_fruit: 3       # ours
  estimate_steps: 1           # ours: each step starts from the previous answer
  fruit_aspect: 1.0           # ours: fruit height / width in the input image (1 = round; web photos resized to a square are not)
  estimate_fruit_aspect: false  # ours: --fruit-aspect auto turns it on
  aspect_tolerance: 1.1       # ours: estimates within 10% of round count as round (litchi are a little oval themselves)
  aspect_steps: 2             # ours: a second estimate on the image the first unstretched, at the estimated size

features:
  window: 40                  # sec. 2.4.2: 40x40 sub-window / training patch
  stride: 4                   # ours: output stride of the feature map (speed)
  colour_window: 16           # sec. 2.4.2 uses the 40x40 window; ours: colour of its central 16x16, so half-size fruit and fruit edges still read as fruit
  coarseness_max_k: 5         # sec. 2.4.1 / Tamura 1978: scales 2^1..2^5 px
  edge_threshold: 12.0        # sec. 2.4.1 / Tamura 1978: t = 12 on 0..255
  line_distance: 4            # sec. 2.4.1 / Tamura 1978: d = 4
  regularity_subwindows: 2    # ours: 2x2 sub-windows of the 40x40 window (paper: not given)
  contrast_power: 0.25        # sec. 2.4.1 / Tamura 1978: n = 1/4
  coarseness_temperature: 0.003  # ours: soft arg-max of S_best (differentiable; grey on 0..1)
  edge_softness: 0.25         # ours: sigmoid width of the edge threshold t (grey levels)
  illumination_norm: none     # sec. 5 (future work): none | grey_world | local_contrast

classifiers:
  knn_k: 5                    # sec. 2.4.2, eq. 4: cosine kNN, k not given (ours: 5)
  knn_soft_temperature: 0.05  # ours: soft, differentiable kNN option
  knn_soft: false             # ours: soft kNN (softmax over the top-k) instead of the vote
  knn_grid_step: 2            # ours: the kNN votes on a 2x coarser grid, bilinear in between (speed); 1 = every cell
  knn_prototypes: 0           # ours: 0 = the whole bank of training patches; N = about N prototypes, each class its share (spherical k-means, speed)
  bayes_var_smoothing: 1.0e-9 # ours: as scikit-learn's GaussianNB (eq. 3 variances)
  bp_hidden: 7                # sec. 2.4.2, eq. 5: J = 7 sigmoid hidden units
  bp_epochs: 300              # ours
  bp_lr: 0.01                 # ours: Adam; 9 taps share a broadcast sample, so keep it small
  svm_c: 1.0                  # sec. 2.4.2, eq. 6-9: hard margin; ours: soft margin with C
  svm_epochs: 500             # ours
  svm_loss: squared_hinge     # ours: squared_hinge (as LinearSVC) | hinge
  fusion: or                  # sec. 2.4.3: OR of the four label sets | vote | learned
  vote_min: 2                 # ours: majority vote needs 2 of 4
  fusion_hidden: 4            # ours: learned fusion (1x1 conv 4->4, sigmoid, 3x3 conv 4->1)
  fusion_epochs: 300          # ours
  fusion_lr: 0.05             # ours
  probability_threshold: 0.5  # sec. 2.4.2: P(fruit|X) > P(non-fruit|X)

recognition:
  circle_method: image        # sec. 2.4.3: CHT of the mask (hough); ours: circles of the image's edges kept by each mask (image), or distance peaks (distance)
  merge_distance_px: 15.0     # sec. 2.4.3: circles closer than 15 px are the same fruit
  label_source: circle        # sec. 2.4.3: label = the circle's bounding box; mask: box of its own mask pixels
  label_reach: 1.5            # ours: mask labels count pixels within 1.5 radii of the centre
  masks:
    morphology: close         # sec. 2.4.3 dilates (paper: dilate); ours: close, keeps the fruit radius
    dilation_radius_px: 10.0  # sec. 2.4.3: 'disk' structuring element, size 10
    closing_radius_px: 3.0    # ours: a small closing keeps the gaps between touching fruit
    min_blob_fraction: 0.1    # ours: drop blobs under 10% of a fruit's area before the morphology
    fill_holes: false         # ours: optional filling of enclosed holes
  circles:
    radius_min_px: 15.0       # sec. 2.4.3: "30 to 50" read as diameters
    radius_max_px: 25.0       # sec. 2.4.3
    radius_widen: 1.25        # ours: search radii [15/1.25, 25*1.25] for the ~2x size spread
    hough_sensitivity: 0.97   # sec. 2.4.3: imfindcircles 'Sensitivity' 0.97
    min_new_fraction: 0.4     # ours: distance method, share of a new disk not yet covered
    min_support: 0.25         # ours: distance method, share of the outline on the mask boundary
    min_fill: 0.9             # ours: distance method, share of the disk inside the mask
    hough_candidates: true    # ours: distance method also verifies HoughCircles circles (tight triples)
  candidates:
    radius_min_px: 9.0        # ours: image method radii at 40 px fruit (fruit 0.45-1.5x the expected size); a judge records its own (fit-judge --radius-min)
    radius_max_px: 30.0       # ours
    blur_sigma_px: 1.5        # ours: hides the bumpy skin, keeps the outlines
    canny_high: 80.0          # ours: HoughCircles param1 on the 0..255 R-B/2 channel
    circularity: 0.3          # ours: HoughCircles HOUGH_GRADIENT_ALT param2 (1 = perfect circle)
    min_fill: 0.6             # ours: a circle is fruit when 60% of its disk is in the classifier's mask
    nms: 0.7                  # ours: one fruit per 0.7 radii
    mask_weight: 0.0          # ours: 1 = search the edges times the blurred fruit region
    fine_radius_max_px: 15.0  # ours: a second search at 2x resolution finds the small fruit (radii 9-15 px) the first misses
    fine_circularity: 0.6     # ours: it asks for rounder circles than the first, as small circles come easily from skin and leaves
    fine_blur_sigma_px: 1.0   # ours: less blur, small fruit have thin outlines
    blob_scales: 8            # ours: bright blobs (LoG maxima) as a third candidate source, for fruit whose outline the seams break
    blob_rim_share: 0.7       # ours: a blob is kept when its rim falls outward on 70% of its length
    blob_rim_drop: 8.0        # ours: ... by more than 8 levels per px of the blurred edge channel
  judge:
    enabled: true             # ours: a bundle's learned judge of candidates (litchi fit-judge: CNN or logistic judge), when it has one, orders and judges them
    merge: false              # ours: --fusion judge keeps the judge's circles unmerged; the centre rule candidates.nms alone tells the same fruit
    flips: 4                  # ours: a CNN head's second look averages 4 mirror images of each crop (1 = none, fastest)
    scales: [0.87, 1.15]      # ours: ... and crops of these times the circle's radius ([] = none, faster)
    group: 0.1                # ours: near-identical corrected circles share one second look (0 = each its own)
    small_fruit_pass: 0.0     # ours: 0.6 = a CNN head also judges the image enlarged 1/0.6 times, for fruit smaller than expected (a head fitted with fit-judge --small-fruit-pass records its own)
    small_fruit_keep: 0.75    # ours: ... and keeps from it the fruit under 0.75 of the expected diameter
    small_fruit_min_score: 0.9  # ours: ... that the head judged at least 0.9 likely (0 = all it keeps)
  detector:
    max_side_px: 2048         # ours: larger images are reduced to 2048 px across; reducing more would shrink small fruit below the ~12 px it was fitted on
    nms_iou: 0.5              # ours: two peaks on one large fruit give one box
    max_fruit: 500            # ours
    link_diameters: 2.2       # ours: the detector's fruit link at 2.2 median diameters (chosen on a held-out fold of bunch boxes)
  clusters:
    link_distance_px: 44.0    # ours: recognised centres scatter by a few px, so they link at 1.1x the paper's rule (synthetic.cluster_distance_px)
    label_source: union       # sec. 2.4.4: union of member labels (circle); ours: of their mask boxes and circles (union) | mask

stereo:
  calibration:
    board_pattern: [11, 8]    # sec. 2.1: calibration board of 11x8 corner points
    square_mm: 25.0           # ours: the paper does not give the square size
    min_views: 3              # ours: sec. 2.1 uses 15 poses; fewer than 3 cannot calibrate
    rectify_alpha: 0.0        # ours: cv2.stereoRectify alpha (0 = only valid pixels)
  matching:
    ncc_threshold: 0.6        # sec. 2.5.2: a match is accepted at NCC >= 0.6
    min_depth_mm: 300.0       # ours: search range; sets the largest disparity
    max_depth_mm: 2000.0      # ours: sets the smallest disparity
    row_tolerance_px: 2       # ours: sec. 2.5.2 epipolar constraint, with rectification slack
    subpixel: true            # ours: parabola fit of the NCC peak
    channel: r_minus_g        # sec. 2.5.1 uses grey; ours: R-G, red fruit on green leaves
    blur_sigma_px: 1.0        # ours: blur both views before NCC a little (skin texture changes between views); chosen on real stereo pairs
    ordering_constraint: false  # sec. 2.5.2 orders matches; ours: off, a 200 mm baseline flips the order of clusters at different depths
    size_prior: true          # ours: a fruit of r px and D mm lies at Z = f D / 2r, so its disparity is B 2r / D
    fruit_diameter_range_mm: [25.0, 40.0]  # ours: litchi are 25-40 mm across
    fruit_fallback: true      # ours: a cluster box that finds no match gets a second chance, fruit by fruit
    max_mean_difference: 0.06 # ours: NCC ignores the mean; a match must also agree in mean (0..1 channel units; 1 = off)
    consistency_px: 5         # ours: left-right check; the matched right window, searched back in the left view, must find its box (0 = off)
    radius_tolerance: 0.25    # ours: recognised radii are within ~25% of the true ones
    outside_weight: 1.0       # ours: NCC weight of box pixels away from the recognised fruit disks (1 = plain NCC)
    support_colour_lab: 0.0   # ours: adaptive support weights (Yoon and Kweon 2006): colour scale in CIELab (0 = plain NCC)
    support_spatial_share: 0.5  # ours: their spatial scale, as a share of the box's side

metrics:
  missed_fraction: 0.25       # sec. 3.1: recognised part below 25% of the fruit = missed
  iou_threshold: 0.5          # ours: box-level metrics on real datasets

training:
  patch_size: 40              # sec. 2.4.2: samples processed into 40x40 px
  fruit_patches: 150          # sec. 2.4.2: 150 mature fruit samples
  background_patches: 150     # sec. 2.4.2: background samples (count not given)
  background_max_overlap: 0.05 # ours: a non-fruit patch may touch annotated fruit on at most 5% of its pixels
  fruit_window: box           # sec. 2.4.2: each fruit's box resized to 40x40 | median: a window of the image's median fruit size | expected: of image.fruit_diameter_px (ours)
  near_miss_share: 0.0        # ours: share of non-fruit patches centred just off a fruit (stops the masks bleeding)
  near_miss_distance_px: [2.0, 8.0]  # ours: their centre's distance to the nearest fruit pixel (px at a 40 px window)
  hard_negatives: 150         # ours: non-fruit windows the first fit calls fruit, added to the background patches for a second fit (0 = off)
  heldout_fraction: 0.25      # ours: held-out patch split for the training report
  seed: 0                     # ours
  finetune_epochs: 0          # ours: end-to-end fine-tuning on whole images (0 = off)
  finetune_lr: 0.01           # ours

synthetic:
  baseline_mm: 200.0          # sec. 2.1: 200 mm between the lens centres
  focal_length_mm: 6.0        # sec. 2.1: 6 mm lenses
  pixel_size_um: 3.75         # sec. 2.1: MV-VD120SC, 1280x960 CCD (3.75 um pixels)
  sensor_width: 1280          # sec. 2.1
  sensor_height: 960          # sec. 2.1
  board_views: 15             # sec. 2.1: 15 poses of the board (stereo.calibration.board_pattern)
  cluster_distance_px: 40.0   # sec. 2.3 / 2.4.4: centres closer than 40 px share a cluster (the categories, the synthetic truth)
  fruit_diameter_mm: 30.0     # ours: litchi are ~25-35 mm across
  depth_range_mm: [400.0, 1500.0]  # ours: fruit 0.4-1.5 m from the cameras
  camera_rotation_deg: 0.0    # ours: extra rotation of the right camera (rectification matters)
  distortion_k1: 0.0          # ours
  distortion_p1: 0.0          # ours
  depth_shape: [1.3, 3.0]     # ours: Beta(a, b) over depth_range_mm: mostly 0.4-1.0 m (fruit 48-24 px)
  min_fruit: 3                # ours: fruit per scene
  max_fruit: 12               # ours
  bunch_size_weights: [0.3, 0.3, 0.15, 0.12, 0.08, 0.05]  # ours: bunches of 1..6 (sec. 2.3 categories A/B/C)
  canopy_leaves: 70           # ours: leaves behind the fruit
  blur_sigma_px: 0.6          # ours: lens blur at 640x480
  noise_std: 0.008            # ours: sensor noise
