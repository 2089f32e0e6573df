# Every tunable of the negobs pipeline, one section per stage (dvc.yaml names them).
# Change a value and `dvc repro` re-runs only the stages that depend on it.

seed: 0

synth:
  # `negobs synth photos` (docs/synth.md). The seed is the top-level `seed` unless set here.
  count: 300                    # image files written, duplicates included
  size: [4032, 3024]            # stored photo size (landscape; portraits are 3024x4032)
  work_size: [1008, 756]        # render resolution, upscaled to `size` before encoding
  background_fraction: 0.12     # originals without any pothole (empty labels)
  portrait_fraction: 0.25       # originals shot in portrait ...
  sideways_fraction: 0.7        # ... of which stored sideways with EXIF Orientation 6 or 8
  gps_fraction: 0.4             # originals with GPS tags
  heic_fraction: 0.02           # originals stored as HEIC (Apple phones)
  png_fraction: 0.02            # originals stored as PNG (no EXIF)
  duplicate_fraction: 0.02      # extra files: byte-identical copies under another name
  reencoded_fraction: 0.03      # extra files: messenger re-encodes (smaller, EXIF stripped)
  reshot_fraction: 0.03         # extra files: same scene, slightly different camera pose
  max_potholes: 4               # per image (1 is the most common)
  camera_height_m: [0.5, 1.7]
  pothole_radius_m: [0.08, 0.4]
  pothole_distance_m: [0.4, 3.0]  # ground distance from the camera foot to a pothole centre
  max_range_m: 12.0             # farthest ground point a frame may see
  m_per_texel: 0.003            # ground texture resolution (coarser for very wide views)
  max_texture_px: 2048
  min_visible: 0.4              # label a pothole only if this fraction is inside the frame
  min_box_frac: 0.02            # ... and its box is at least this fraction of the short side
  jpeg_quality: [85, 95]
  reencoded_long_side: 1600
  reencoded_quality: 70

ingest:
  size: 412                  # px of the side below (thesis: shorter side 412, e.g. 549x412)
  side: shorter              # shorter | longer
  upscale: false             # never enlarge a photo smaller than `size` (kept as it is)
  interpolation: lanczos     # lanczos | bicubic | bilinear | hamming | box | nearest
  jpeg_quality: 95           # output JPEG quality (no EXIF, GPS, XMP, ICC or comment)
  alpha: white               # transparent pixels: composite on white | drop the alpha channel
  near_duplicate_phash: 10   # max Hamming distance (of 64 bits) of the perceptual hashes ...
  near_duplicate_dhash: 10   # ... AND of the difference hashes for a near-duplicate
  label_errors: refuse       # a photo whose labels have errors: refuse | keep (boxes read)
  max_pixels: 200000000      # decompression-bomb limit (header checked before decoding)
  max_decode_mb: 1024        # memory one decoded photo may take (checked before decoding)
  contributor: unknown       # recorded for newly ingested photos (--contributor overrides)
  licence: unknown           # recorded for newly ingested photos (--licence overrides)

labels:
  # The expected class names (class id = position); data/labels/classes.txt must agree.
  classes: [pothole]
  # A YOLO box and a VOC box of the same image agree at IoU >= agreement_iou, or when every
  # edge is within agreement_px pixels (VOC stores integers).
  agreement_iou: 0.9
  agreement_px: 1.0
  # How far a box may spill over the image border before it is an error (then clipped):
  # YOLO in normalised units, VOC in pixels.
  yolo_tolerance: 0.0001
  voc_tolerance_px: 1.0
  # An image without a label: warning (false) or error (true).
  require_labels: false
  # Drop images whose labels have errors (listed in the output) instead of failing.
  skip_invalid: false
  # From parallel_min_files label stems on, `workers` processes (this one included) check
  # them (0: one per CPU core; 1: this process only); the report is the same, in the same
  # order. Fewer stems: this process alone. Measured: `python benchmarks/bench_labels.py`
  # (docs/labels.md "Speed").
  workers: 0
  parallel_min_files: 4000

split:
  # `negobs split` (docs/split.md). A duplicate group's score, sha256(seed, group key) in
  # [0, 1), puts it in val below val_fraction, in test below val_fraction + test_fraction,
  # else in train: stable as the dataset grows. Val picks the checkpoint and stops training;
  # every reported number is computed on test. The thesis's 80/20 (no test split):
  # `negobs split --val-fraction 0.2 --test-fraction 0`.
  # Independent of the global `seed`, so retraining with other seeds keeps the split.
  val_fraction: 0.1
  test_fraction: 0.1
  seed: 0
  # A near-duplicate link of the ingest stage (both hashes within ingest.near_duplicate_*)
  # holds only when the two photos show the same scene: ORB features matched with Lowe's
  # ratio test and at least min_inliers of them on one RANSAC homography. Groups join only
  # when every pair across them holds (complete linkage). method: none trusts the hashes.
  # Measured: `python benchmarks/bench_scene_groups.py` (docs/split.md).
  scene_check:
    method: orb
    features: 1000
    ratio: 0.75
    ransac_px: 5.0
    min_inliers: 25
    same_picture_ncc: 0.99   # ... or 64x64 grey thumbnails this correlated (re-encode, resize)

stats:
  # Per-image truth files whose categorical fields (surface, fill, lighting...) are counted,
  # joined to the manifest by the source file name. Missing files are skipped (real photos).
  truth:
    - data/synthetic/scenes.json

train:
  # `negobs train --model M [--family F]` (docs/training.md). Images are stored at 412 px
  # (shorter side) but the network input must be a multiple of 32: every image is
  # letterboxed (scaled to fit, padded grey 114, centred) to `input_size`.
  family: cpu            # the family `negobs train` and `dvc repro` use
  families:
    cpu:                 # small: trains on the synthetic default in minutes on 2 cores
      input_size: 256    # letterbox 412 px images to 256 x 256 (320: ~1.6x the compute)
      batch_size: 8      # small batches: more updates in a short budget
      val_interval: 2    # validate (AP50 on val, best.pt) every 2 epochs and at the end
      epochs: 300        # upper bound; the time budget below normally ends training first
      optimizer: adamw   # adamw | sgd
      lr: 0.004          # high for a short run from scratch (tuned on the synthetic default)
      final_lr_ratio: 0.1    # cosine decays to lr * this
      momentum: 0.937        # AdamW beta1 / SGD momentum
      weight_decay: 0.0005
      warmup_epochs: 1
      ema_decay: 0.998       # EMA window ~ 1 / (1 - decay) = 500 updates: short runs
      ema_tau: 200           # EMA decay warm-up (updates)
      patience: 40           # early stopping: epochs without a val AP50 gain
      grad_clip: 10.0
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.75, 1.25],
                translate: 0.1, affine: 0.7, blur: 0.05, noise: 0.05, mosaic: 0.0}
      # budget for all three together ~11 min on 2 cores (make demo must stay < ~30 min,
      # install included): tinyyolo gets the most, the thesis's choice and the deployed model.
      models:
        tinyyolo:
          time_budget_minutes: 5
          arch: {width: 0.5}                     # yolov4-tiny.cfg, channels x 0.5
        resnet:
          time_budget_minutes: 3
          arch: {block: basic, layers: [1, 1, 1, 1], width: 0.5}   # ResNet-10, half width
        densenet:
          time_budget_minutes: 3
          arch: {growth_rate: 12, block_config: [2, 4, 6, 4], num_init_features: 32, bn_size: 4}
    # The recipe study on real photos (eval/results/real-photos.md): the cpu family with the
    # augmentations Ultralytics relies on for small objects (mosaic, wider scale range);
    # `real` at 320 px input, `real256` the same at the cpu family's 256 px. At 5 minutes of
    # CPU training both scored below `cpu` on val, so `cpu` stays the default.
    real:
      input_size: 320
      batch_size: 8
      val_interval: 2
      epochs: 300
      optimizer: adamw
      lr: 0.004
      final_lr_ratio: 0.1
      momentum: 0.937
      weight_decay: 0.0005
      warmup_epochs: 1
      ema_decay: 0.998
      ema_tau: 200
      patience: 40
      grad_clip: 10.0
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.5, 1.5],
                translate: 0.1, affine: 0.7, blur: 0.05, noise: 0.05, mosaic: 0.5}
      models:
        tinyyolo:
          time_budget_minutes: 8
          arch: {width: 0.5}
    real256:
      input_size: 256
      batch_size: 8
      val_interval: 2
      epochs: 300
      optimizer: adamw
      lr: 0.004
      final_lr_ratio: 0.1
      momentum: 0.937
      weight_decay: 0.0005
      warmup_epochs: 1
      ema_decay: 0.998
      ema_tau: 200
      patience: 40
      grad_clip: 10.0
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.5, 1.5],
                translate: 0.1, affine: 0.7, blur: 0.05, noise: 0.05, mosaic: 0.5}
      models:
        tinyyolo:
          time_budget_minutes: 8
          arch: {width: 0.5}
    # Transfer between cameras (eval/results/real-photos.md, "crossed"): the two real sets'
    # potholes differ ~3x in size (median 32 px vs 10 px at 256), so this recipe widens the
    # scales the model sees both ways: zoom-in crops around a box (small -> large), scale
    # down to 0.4 (large -> small), multi-scale batches, and yolov4-tiny's scale-neutral
    # anchors instead of k-means of the training boxes.
    transfer:
      input_size: 256
      batch_size: 8
      val_interval: 2
      epochs: 300
      optimizer: adamw
      lr: 0.004
      final_lr_ratio: 0.1
      momentum: 0.937
      weight_decay: 0.0005
      warmup_epochs: 1
      ema_decay: 0.998
      ema_tau: 200
      patience: 40
      grad_clip: 10.0
      anchors: yolov4-tiny     # data (k-means of the training boxes) | yolov4-tiny
      multi_scale: [0.75, 1.25]  # each batch resized by a factor in this range (x 32 px)
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.4, 1.25],
                translate: 0.1, affine: 0.7, blur: 0.05, noise: 0.05, mosaic: 0.0,
                zoom: 0.25, zoom_range: [1.5, 4.0]}
      models:
        tinyyolo:
          time_budget_minutes: 8
          arch: {width: 0.5}
    # The schedule of the study (round 2): `transfer` with YOLOv5's SGD (lr 0.01, momentum
    # 0.937) instead of AdamW (lr 0.004).
    transfer_sgd:
      input_size: 256
      batch_size: 8
      val_interval: 2
      epochs: 300
      optimizer: sgd
      lr: 0.01
      final_lr_ratio: 0.1
      momentum: 0.937
      weight_decay: 0.0005
      warmup_epochs: 1
      ema_decay: 0.998
      ema_tau: 200
      patience: 40
      grad_clip: 10.0
      anchors: yolov4-tiny
      multi_scale: [0.75, 1.25]
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.4, 1.25],
                translate: 0.1, affine: 0.7, blur: 0.05, noise: 0.05, mosaic: 0.0,
                zoom: 0.25, zoom_range: [1.5, 4.0]}
      models:
        tinyyolo:
          time_budget_minutes: 8
          arch: {width: 0.5}
    thesis:              # the thesis's networks, for users with a GPU
      input_size: 416
      batch_size: 16
      epochs: 300
      optimizer: adamw
      lr: 0.0001         # the thesis's learning rate (Chapter 4: "Learning Rate = 1e-4")
      final_lr_ratio: 0.05
      momentum: 0.937
      weight_decay: 0.0005
      warmup_epochs: 3
      ema_decay: 0.9999
      ema_tau: 2000
      patience: 50
      grad_clip: 10.0
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.5, 1.5],
                translate: 0.1, affine: 0.8, blur: 0.05, noise: 0.05, mosaic: 0.5}
      models:
        tinyyolo:
          arch: {width: 1.0}                     # yolov4-tiny.cfg as is
        resnet:
          arch: {block: bottleneck, layers: [3, 4, 6, 3], width: 1.0}    # ResNet-50
        densenet:
          arch: {growth_rate: 32, block_config: [6, 12, 48, 32], num_init_features: 64,
                 bn_size: 4}                     # DenseNet-201
        darknet:         # yolov4-tiny.cfg itself, 1 class (`negobs train --model darknet
          anchors: cfg   # --family thesis [--weights yolov4-tiny.conv.29]`): the thesis's network
          arch: {cfg: ../shared/weights/yolov4-tiny.cfg}   # relative to this file
    # COCO Yolo-Fastest 1.1 / 1.1-xl fine-tuned (docs/training.md "Darknet models"): backbone
    # and neck from the user's Darknet .weights (`--weights PATH`, required), the [yolo]
    # heads' last convs re-made for 1 class. lr / freeze / warm-up chosen on the training
    # set's val split (docs/training.md).
    fastest:
      input_size: 320    # the authors' COCO input
      batch_size: 8
      val_interval: 2
      epochs: 300
      optimizer: adamw
      lr: 0.005          # val AP50 after 140 steps: lr 1e-3 0.10, 2e-3 0.22, 5e-3 0.40, 1e-2 0.41
      final_lr_ratio: 0.1
      momentum: 0.937
      weight_decay: 0.0005
      warmup_epochs: 0.3   # 0.3: 0.42, 1: 0.40 (within the noise of 51 val images)
      freeze_epochs: 0   # 1 epoch with the loaded layers frozen (BN too): 0.33 (vs 0.40)
      require_weights: true
      weights: null      # or --weights PATH
      ema_decay: 0.998
      ema_tau: 200
      patience: 40
      grad_clip: 10.0
      anchors: data      # k-means of the training boxes (the heads are new anyway)
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.75, 1.25],
                translate: 0.1, affine: 0.7, blur: 0.05, noise: 0.05, mosaic: 0.0}
      models:
        darknet:
          time_budget_minutes: 8
          arch: {cfg: ../shared/weights/yolo-fastest-1.1/yolo-fastest-1.1.cfg}
    fastest_xl:          # fastest's recipe (chosen on fastest; not tuned separately)
      input_size: 320
      batch_size: 8
      val_interval: 2
      epochs: 300
      optimizer: adamw
      lr: 0.005
      final_lr_ratio: 0.1
      momentum: 0.937
      weight_decay: 0.0005
      warmup_epochs: 0.3
      freeze_epochs: 0
      require_weights: true
      weights: null
      ema_decay: 0.998
      ema_tau: 200
      patience: 40
      grad_clip: 10.0
      anchors: data
      augment: {flip: 0.5, hsv: 0.5, brightness_contrast: 0.3, scale: [0.75, 1.25],
                translate: 0.1, affine: 0.7, blur: 0.05, noise: 0.05, mosaic: 0.0}
      models:
        darknet:
          time_budget_minutes: 8
          arch: {cfg: ../shared/weights/yolo-fastest-1.1/yolo-fastest-1.1-xl.cfg}

evaluate:
  # `negobs evaluate` (docs/training.md): the checkpoint's own input size and letterbox.
  conf_threshold: 0.001          # keep low scores: AP integrates the whole PR curve
  nms_iou: 0.45
  iou_threshold: 0.70            # TP/FP/FN matching: the thesis's IoU
  count_conf_thresholds: [0.25]  # TP/FP/FN counted here + at localize.conf_threshold (deployed)
  latency_runs: 30               # torch CPU latency: median of this many batch-1 forwards

export:
  nms: false            # NMS inside the ONNX graph (a `detections` output); off: numpy NMS
  iou_threshold: 0.45
  max_detections: 300
  parity_images: 0      # validation images compared torch vs onnxruntime (0 = all)
  parity_batch: 4       # batch of the parity check (exercises the dynamic batch axis)
  input_size: 0         # graph input size (multiple of 32); 0 = the trained size. A test-time
                        # size, chosen on val (`negobs evaluate --input-size`, real-photos.md)

bench:
  threads: 0            # onnxruntime intra-op threads (0 = all cores)
  warmup: 10
  min_iterations: 50    # timed runs per model: at least this many ...
  min_seconds: 3.0      # ... and at least this long
  max_iterations: 2000
  int8_mode: static     # static (calibrated on train images) or dynamic
  int8_calib_images: 64
  int8_calibration: percentile  # minmax | percentile | entropy: activation ranges (static mode);
                                # chosen on val (demo model of 2026-12-22, AP50 change on val:
                                # minmax -1.3, percentile -0.4, entropy -1.3 points)
  # `negobs quantize` fails (exit 1, the dvc stage stops) when the int8 model's AP50 on the
  # test split is more than this below the float model's (absolute AP50, same images, one run)
  int8_max_ap50_drop: 0.02
  # stop: a failed gate fails `negobs quantize` (exit 1). report: the verdict is recorded
  # (eval/int8.json `passed`, `recommended`; the summary) and the stage goes on. The demo's test
  # split holds ~16 boxes, one box ~6 AP50 points: its int8 verdict is a finding, not a crash.
  int8_gate: report

mount:
  # The camera on the chair (docs/hazards.md "The mount"): one for the hazard map, incline,
  # edge, the depth channel of `negobs localize` and the ride. `--camera-height`, `--tilt`
  # and `--lateral-offset` override it on the command line. Synthetic scenes carry their own.
  # The only mount on the chair's path, whatever the --preset (the thesis preset's mounts below
  # are its chapters' reproduction settings: docs/geometry.md "The mount").
  camera_height_m: 0.53     # optical centre above level ground
  tilt_deg: 30.0            # nominal pitch, nose down (the IMU gives the frame's attitude)
  lateral_offset_m: 0.0     # camera X from the chair's centreline, + right (ch. 4: left foot holder)

localize:
  # depth of a point of interest = median of the valid pixels in a window just inside the
  # box corner (centred on E); fewer than min_valid_px valid pixels = unknown depth
  window_px: 5
  min_valid_px: 3
  depth_min_m: 0.1          # readings outside [depth_min_m, depth_max_m] are not depth
  depth_max_m: 10.0
  warn_distance_m: 1.0      # the thesis's safety distance on B, C, D
  margin_m: 0.05            # uncertainty margin: warn at nearest <= warn_distance_m + margin_m
  warn_on_invalid: true     # a point with no valid depth makes the detection invalid and warn
  conf_threshold: 0.60      # the detector's threshold for detect, localize and ride (thesis: > 60 %)
  # `negobs localize evaluate`: a synthetic scene's depth channel reads the truth's attitude as
  # an IMU would: pitch and roll each + gaussian noise of this sigma (deg), drawn from
  # imu_noise_seed and the scene id (the same every run); scoring keeps the exact truth
  imu_noise_deg: 0.5
  imu_noise_seed: 0
  synth:                    # negobs synth rgbd
    count: 60
    mounts:                 # cycled over the scenes
      - {height_m: 0.35, tilt_deg: 35.0}   # ch. 4 (left foot holder)
      - {height_m: 0.53, tilt_deg: 30.0}   # ch. 5-6
    near_m: [0.35, 1.6]     # ground distance of the pothole's near edge
    width_m: [0.2, 0.7]     # about the pothole's diameter
    depth_m: [0.03, 0.10]   # depth of the depression
    lateral_m: [-0.35, 0.35]
    beside: 10              # then this many scenes with the pothole beside the chair's corridor:
    beside_near_m: [0.4, 1.0]   # its near edge this far ahead (ground)
    beside_gap_m: [0.1, 0.3]    # its inner side this far beyond the corridor's edge
    beside_offset_m: 0.25       # their camera this far off the centreline, towards the pothole
    corridor_half_width_m: 0.5  # their truth's corridor: hazards chair_width_m / 2 + corridor_margin_m
    dropout_rate: 0.01      # D435i-like noise: random dropouts, holes at depth edges
    edge_hole_px: 1
    noise: true

geometry:
  # Point-cloud incline (ch. 5) and edge/curb (ch. 6) assessment. Keys shared by both
  # assessors sit in `cloud` / `planes`; `incline` / `edge` may override them.
  # `presets.thesis` holds the thesis's own values (`--preset thesis`): a preset sets only
  # what it changes (a key left out or null keeps the value above it).
  cloud:
    depth_min_m: 0.2          # passthrough on camera depth Z
    depth_max_m: 4.0
    crop_x_m: [-3.0, 3.0]     # passthrough on lateral X (level frame)
    crop_z_m: [-2.0, 2.0]     # passthrough on height Z (level frame)
    pixel_stride: 2           # every 2nd pixel of an 848x480 frame
    voxel_m: 0.06             # voxel grid leaf (before the k-NN outlier filter)
    sor_neighbors: 8
    sor_std_ratio: 2.0
    normal_neighbors: 8
  planes:
    ransac_threshold_m: 0.02
    ransac_iterations: 300
    max_planes: 6
    min_plane_points: 40
    normal_max_deg: 30.0
    cell_m: 0.04
    assign_tol_m: 0.03
    cell_rms_max_m: 0.08
    seed: 0
  incline:
    max_gradient: "1:12"      # BS 8300-1 / ADA maximum: atan(1/12) = 4.76 deg
    max_angle_deg: null       # set a number to give the limit in degrees instead
    min_width_m: 1.0          # 0.6 m wheelchair + 0.4 m (thesis)
    angle_margin_deg: 0.5     # measurement uncertainty, added to the slope
    width_margin_m: 0.05      # ... subtracted from the width
    check_pre_inclination: true
    min_incline_deg: 1.0
    max_incline_deg: 35.0
    ground_distance_tol_m: 0.025
    ground_angle_tol_deg: 4.0
    adjacent_tol_m: 0.08
    min_slope_length_m: 0.25
    fit_margin_m: 0.12
    separation_m: 0.03
    end_offset_m: 0.05
    end_band_m: 0.25
    width_bin_m: 0.02
    min_area_m2: 0.2
    min_band_points: 30
    min_contiguity: 0.6
  edge:
    margin_m: 1.0
    corridor_half_width_m: 0.5
    strip_m: 0.05
    max_ground_tilt_deg: 10.0
    ground_distance_tol_m: 0.06
    far_rank: 2
    edge_gap_m: 0.10
    drop_m: 0.05
    min_ground_points: 200
  scenes:                     # negobs synth geometry
    widths_per_angle: 3       # ramps: 16 angles x up/down x with/without pre x this
    edge_step_m: 0.1          # curbs and stair tops every 0.1 m from 0.5 to 2.5 m
    hazard_step_m: 0.2        # hazard scenes (pothole, trench, no_return, beside, flat, shallow)
                              # every 0.2 m from 0.6 to 2.6 m
    # Held-out hazard scenes (docs/geometry.md "Held-out scenes"): small pits, small gaps,
    # depth scale errors, IMU pitch errors, flat, low mounts; D4xx sensor model on every one.
    eval_seed: 20190419       # their own seed: never `seed`, nothing is tuned on it
    held_out_per_kind: 40     # scenes per family (6 families); 0 = none
    sensor:                   # the D4xx model (synth.depth_noise.SensorModel; the map never uses it)
      correlated_rel: 0.01    # smooth depth error, std as a share of z (real floor: 1-2 %)
      corr_length_px: 20.0    # ... its autocorrelation is 1/e at this lag (px at 848 wide)
      flying_rate: 0.6        # share of pixels at a depth jump reading between its two sides
      left_band_px: 48.0      # invalid band at the left edge (px at 848; real: 28-47)
      right_band_px: 32.0     # ... at the right edge (colour-aligned frames; real: 26-93)
      hole_fraction: 0.05     # share of pixels lost in blobs (specular / textureless floor)
      hole_size_px: 14.0      # blob scale (px at 848)
      far_rate: 0.005         # share of pixels truly beyond far_min_m reading garbage ...
      far_min_m: 2.0
      far_max_m: 65.535       # ... up to this (the 16-bit maximum in mm)
  presets:
    thesis:
      incline:                # chapter 5
        cloud: {depth_min_m: 0.0, depth_max_m: 2.0, voxel_m: 0.07, sor_neighbors: 50,
                sor_std_ratio: 7.0, normal_neighbors: 50}
        planes: {ransac_threshold_m: 0.01, normal_max_deg: 90.0}
        max_angle_deg: 8.0    # the thesis's limit (from a unit error: 1:12 is 4.76 deg)
        angle_margin_deg: 0.0
        width_margin_m: 0.0
        check_pre_inclination: false
        # chapter 5's mount: a reproduction setting (negobs geometry evaluate --preset thesis
        # only; the chair's commands take `mount:`)
        mount: {camera_height_m: 0.53, tilt_deg: 30.0}
      edge:                   # chapter 6
        cloud: {depth_min_m: 0.0, depth_max_m: 2.0, crop_x_m: [-5.0, 5.0],
                crop_z_m: [-2.0, 2.0], sor_neighbors: 50, sor_std_ratio: 8.0}
        planes: {ransac_threshold_m: 0.05}
        mount: {camera_height_m: 0.5324}  # chapter 6's mount height (reproduction only, as above)

hazards:
  # Negative obstacles from one depth frame (`negobs.deploy.geometry.hazards`, docs/hazards.md): the hazard
  # map of the ground ahead and the path decision. `negobs edge`, `negobs geometry evaluate`
  # and the depth channel of `negobs localize evaluate` use it; the camera height is `mount:`'s.
  ground_height_tol_m: 0.12   # the fitted ground must lie this close to that height ...
  max_ground_tilt_deg: 5.0    # ... and tilt at most this much after IMU levelling (more: the IMU
                              # disagrees with the ground, or a slope steeper than 1:12 under the chair)
  ground_band_m: 0.04         # points this close to the ground fit its plane
  depth_min_m: 0.2            # readings outside [min, max] are no depth
  depth_max_m: 6.0
  pixel_stride: 2             # every 2nd pixel of the frame in both directions
  min_ground_points: 500      # fewer ground points: cannot assess (STOP)
  cell_m: 0.10                # grid cell on the ground
  range_m: 3.0                # grid: this far ahead ...
  lateral_m: 1.5              # ... and this far to each side
  depression_m: 0.03          # below the ground by more than this: depression / drop (thesis: 3-10 cm)
  rim_fraction: 0.5           # cells half as low that touch a depression join it (its rim)
  noise_sigmas: 3.0           # ... and by this many of the frame's own noise of a cell's mean
  height_sigma_floor_m: 0.004 # the least noise a cell's mean height is given
  noise_bin_m: 0.5            # that noise is measured from the frame per this much of range
  raised_m: 0.05              # readings this far above the ground ...
  raised_min_area_m2: 0.001   # ... showing this much surface in a cell: raised (not flying pixels)
  raised_clearance_m: 0.05    # raised hazards bound the GO within chair_width / 2 + this
  band_max_frac: 0.2          # no depth from an image edge this far in: out of view (D4xx bands:
                              # fx * baseline / z wide, ~15 % of a D415 frame at 0.3 m)
  mount_height_tol_m: 0.02    # how well mount.camera_height_m is known: every distance is
                              # shrunk by (height - this) / the ground's measured height (<= 1)
  pit_range_m: 2.0            # sub-cell evidence this far ahead: pits and holes a caster drops in
  pit_jump_m: 0.04            # a pit: readings this far beyond the ground of the rows just nearer,
  pit_sigmas: 5.0             # ... and this many of the frame's own jump noise,
  pit_low_m: 0.01             # ... at least this below the ground,
  pit_min_pixels: 3           # ... at least this many (strided) pixels (holes too),
  pit_min_width_m: 0.06       # ... at least this wide
  hole_min_width_m: 0.08      # missing depth on the ground that holds a square this wide ...
  hole_cell_m: 0.01           # ... on a grid of the ground this fine: unknown ground
  min_expected: 4             # fewer pixel rays reach a cell: out of view
  min_valid_fraction: 0.5     # fewer valid readings than this share of them (the rest lost: no
                              # depth or off the ground): unknown
  min_hazard_cells: 2         # smaller groups of hazard cells are noise
  chair_width_m: 0.70         # corridor = |X| <= chair_width / 2 + corridor_margin (holes, drops,
  corridor_margin_m: 0.15     # unknown ground), centred on the chair (mount.lateral_offset_m)
  margin_m: 1.0               # GO at most (nearest in-corridor hazard or view end) - this

release:
  # `negobs add` (crowdsourced batches) and `negobs release` (docs/release.md)
  max_file_mb: 50           # a photo/label/archive entry larger than this is refused
  max_batch_files: 5000     # files in one `negobs add` batch
  max_batch_mb: 4096        # bytes in one batch (streamed to a staging folder, checked as read)
  max_compression_ratio: 100  # an archive entry (> 1 MiB) that unpacks to more is refused
  keep_icc: true            # our copy of a photo keeps its ICC colour profile (docs/release.md)
  repro_target: stats       # `negobs add` runs `dvc repro <this>` (ingest..stats) afterwards;
                            # `negobs release` needs `dvc status <this> --with-deps` clean

ride:
  # `negobs ride SOURCE` (docs/ride.md): one decision per frame, with hysteresis
  warn_m: 1.8               # an obstacle within this forward distance: WARN ...
  stop_m: 1.0               # ... within this: STOP (the thesis's 1 m safety distance)
  raise_n: 2                # a warning is raised on raise_n of the last raise_m frames
  raise_m: 3
  clear_n: 3                # ... and cleared on clear_n GO of the last clear_m frames
  clear_m: 4
  target_fps: 15.0          # budget: over it, incline and edge run every geometry_every-th frame
  budget: live              # live (camera only) | always | off
  max_speed_mps: 1.7        # a reused finding is moved this much nearer per second of age
  max_age_frames: 2
  geometry_every: 3         # over budget: incline and edge on every n-th frame (n-1 <= max_age)
  detector_threads: 0       # onnxruntime intra-op threads (0: 1 when parallel on >1 core, else 1 per core)
  parallel: true            # the detector in its own thread beside the depth channels
  stages: [detector, hazards, incline, edge]   # drop incline/edge for speed (docs/ride.md)
  geometry:                 # the ride's own settings (ride frames only; null: geometry's/hazards')
    pixel_stride: 4         # geometry.cloud.pixel_stride of incline and edge's level cloud
    voxel_m: 0.08           # geometry.cloud.voxel_m
    ransac_iterations: 150  # geometry.planes.ransac_iterations
    hazard_pixel_stride: 3  # hazards.pixel_stride of the hazard map
  # The blind zone (docs/ride.md): the ground from the chair to the first image row that sees
  # it. A GO needs it seen clear by earlier frames, moved by the source's odometry; else the
  # frame is cannot_assess. A source without odometry (a .bag, a camera, a plain frame
  # folder) cannot verify it: NO frame is GO unless blind_zone is assume_clear, which means
  # YOU vouch for the ground next to the chair.
  blind_zone: require_seen  # require_seen | assume_clear
  blind_memory_s: 5.0       # views of the corridor kept this long ...
  blind_memory_frames: 150  # ... and at most this many (a standing chair keeps one)
  blind_max_turn_deg: 5.0   # views taken at a heading this far off are forgotten (a turn)
  blind_odometry_error: 0.05  # odometry error: a view moved d metres loses 0.05 d at each end
  synth:                    # negobs synth ride
    speed_mps: 1.0
    fps: 10.0                # frames per second of the recording (10 cm per frame)
    height_m: 0.53
    tilt_deg: 30.0
    approach_m: [4.0, 0.5]  # each obstacle from 4 m to 0.5 m ahead
    flat_m: 4.0             # the flat segment (false warnings)
    segments: [flat, pothole, ramp, curb, pothole]   # layout segments only
    layout: continuous      # continuous: one road driven through (docs/ride.md; its truth
                            # holds the sensor's unread ground) | segments (the above)
    road_m: 15.0            # continuous: the road's length, obstacles at random spacing
    potholes_in_path: 2     # the chair stops 0.5-0.8 m before each, then the way is cleared
    potholes_beside: 2      # beside the corridor, driven past
    ramps: 1                # too steep, in the path (stop, cleared)
    curbs: 1                # across the path: stop, turn in place by turn_deg, drive on
    pothole_size_m: [0.1, 0.6]
    accel_mps2: 1.0
    wait_frames: 3          # frames standing before an obstacle
    turn_deg: 90.0
    turn_dps: 60.0
  evaluate:                 # negobs synth ride --held-out: rides no setting was chosen on
    seeds: [1, 2, 3]        # (the default ride is seed 0 at 1 m/s)
    speeds: [0.5, 1.0, 1.5] # m/s; the i-th seed at the i-th speed
    product: false          # true: every seed at every speed
