# The negobs pipeline. Each stage calls one `negobs` command; params come from params.yaml.
# Stage owners: keep cmd / deps / params / outs of your stage accurate.
# `dvc metrics show eval/headline.json`: the headline numbers (the last stage, `summary`);
# `dvc plots show`: the PR curves of the detectors side by side (docs/outputs.md).
stages:
  summary:
    # runs last (its deps are the other stages' results); first in this file so that its
    # row heads `dvc metrics show` (rows follow this file's order): the headline numbers in
    # one short JSON (docs/outputs.md): AP50 and FPS per detector, the rides' late and unsafe
    # counts
    cmd: negobs summary --headline eval/headline.json --markdown eval/demo-results.md
    deps:
      - eval/tinyyolo/metrics.json
      - eval/resnet/metrics.json
      - eval/densenet/metrics.json
      - eval/bench.json
      - eval/ride/metrics.json
      - eval/ride/held_out.json
      - eval/ride/run
      - eval/dataset/stats.json
      - eval/int8.json
      - eval/localize/metrics.json
      - eval/geometry/metrics.json
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/core/errors.py
      - src/negobs/core/io.py
      - src/negobs/lab/summary.py
    metrics:
      - eval/headline.json:
          cache: false
    outs:
      - eval/demo-results.md:
          cache: false
  synth:
    cmd: negobs synth photos --out data/synthetic
    deps:
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/cli/synth.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/labels/types.py
      - src/negobs/pipeline/synth/photos.py
      - src/negobs/pipeline/synth/render.py
    params:
      - seed
      - synth
    outs:
      - data/synthetic
  ingest:
    # data/raw: crowdsourced batches (`negobs add`, docs/release.md); both roots always, so
    # image ids (`synthetic__<name>`, `raw__<batch>__<name>`) stay stable as batches arrive
    cmd: negobs ingest data/synthetic data/raw --out data --quiet
    deps:
      - data/synthetic
      - data/raw
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/ingest.py
      - src/negobs/cli/params.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/labels/classes.py
      - src/negobs/labels/masks.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/voc.py
      - src/negobs/labels/yolo.py
      - src/negobs/pipeline/data/dedupe.py
      - src/negobs/pipeline/data/ingest.py
      - src/negobs/pipeline/data/ingest_outputs.py
      - src/negobs/pipeline/data/ingest_rows.py
      - src/negobs/pipeline/data/ingest_scan.py
      - src/negobs/pipeline/data/manifest.py
    params:
      - ingest
    outs:
      # persist: outputs stay in place between runs, so a re-run only processes new or
      # changed photos (negobs ingest is incremental and removes outputs of vanished photos)
      - data/images:
          persist: true
      - data/labels:
          persist: true
      - data/manifest.csv:
          persist: true
      - data/ingest_report.json:
          persist: true
          cache: false
  labels:
    cmd: negobs labels build --labels data/labels --images data/images --out labels
    deps:
      - data/labels
      - data/images
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/labels.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/labels/classes.py
      - src/negobs/labels/coco.py
      - src/negobs/labels/convert.py
      - src/negobs/labels/params.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/validate.py
      - src/negobs/labels/voc.py
      - src/negobs/labels/yolo.py
    params:
      - labels
    outs:
      - labels/yolo
      - labels/voc
      - labels/classes.txt
      - labels/coco.json
      - labels/report.json:
          cache: false
  split:
    cmd: negobs split --manifest data/manifest.csv --labels labels/yolo --images data/images
      --out data/splits --dataset-yaml data/dataset.yaml
    deps:
      - data/manifest.csv
      - data/images
      - labels/yolo
      - labels/classes.txt
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/cli/split.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/labels/classes.py
      - src/negobs/labels/coco.py
      - src/negobs/labels/masks.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/voc.py
      - src/negobs/labels/yolo.py
      - src/negobs/pipeline/data/dedupe.py
      - src/negobs/pipeline/data/ingest.py
      - src/negobs/pipeline/data/ingest_outputs.py
      - src/negobs/pipeline/data/ingest_rows.py
      - src/negobs/pipeline/data/ingest_scan.py
      - src/negobs/pipeline/data/manifest.py
      - src/negobs/pipeline/data/split.py
    params:
      - split
      - ingest.near_duplicate_phash
      - ingest.near_duplicate_dhash
    outs:
      - data/splits
      - data/dataset.yaml
  stats:
    cmd: negobs stats --manifest data/manifest.csv --labels labels/yolo --images data/images
      --splits data/splits --out eval/dataset
    deps:
      - data/manifest.csv
      - data/images
      - labels/yolo
      - labels/classes.txt
      - data/splits
      - data/synthetic/scenes.json
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/cli/stats.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/labels/classes.py
      - src/negobs/labels/coco.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/yolo.py
      - src/negobs/pipeline/data/dedupe.py
      - src/negobs/pipeline/data/split.py
      - src/negobs/pipeline/data/stats.py
    params:
      - stats
    metrics:
      - eval/dataset/stats.json:
          cache: false
    plots:
      - eval/dataset/boxes_per_image.csv:
          cache: false
          x: boxes
          y: images
          template: bar_horizontal
          title: Potholes per image
      - eval/dataset/area_ratio.csv:
          cache: false
          x: area_ratio_pct
          y: boxes
          template: bar_horizontal
          title: Box area / image area (Eq. 3.1), 5 % bins
      - eval/dataset/boxes.csv:
          cache: false
          x: width_rel
          y: height_rel
          template: scatter
          title: Box width vs height (relative to the image)
      - eval/dataset/boxes_per_image.png:
          cache: false
      - eval/dataset/box_sizes.png:
          cache: false
      - eval/dataset/area_ratio.png:
          cache: false
      - eval/dataset/box_aspect.png:
          cache: false
  train:
    foreach:
      - tinyyolo
      - resnet
      - densenet
    do:
      cmd: negobs train --model ${item} --quiet
      deps:
        - data/splits/train.txt
        - data/splits/val.txt
        - data/images
        - labels/yolo
        - labels/classes.txt
        # the negobs code it runs, file by file (tests/test_dvc_deps.py)
        - src/negobs/__init__.py
        - src/negobs/cli/__init__.py
        - src/negobs/cli/options.py
        - src/negobs/cli/params.py
        - src/negobs/cli/train.py
        - src/negobs/core/errors.py
        - src/negobs/core/imageio.py
        - src/negobs/core/io.py
        - src/negobs/core/params.py
        - src/negobs/deploy/runtime/detector.py
        - src/negobs/deploy/runtime/letterbox.py
        - src/negobs/deploy/runtime/metadata.py
        - src/negobs/deploy/runtime/postprocess.py
        - src/negobs/labels/classes.py
        - src/negobs/labels/coco.py
        - src/negobs/labels/problems.py
        - src/negobs/labels/types.py
        - src/negobs/labels/yolo.py
        - src/negobs/pipeline/dataset.py
        - src/negobs/pipeline/metrics.py
        - src/negobs/pipeline/training/anchors.py
        - src/negobs/pipeline/training/augment.py
        - src/negobs/pipeline/training/backbones.py
        - src/negobs/pipeline/training/checkpoint.py
        - src/negobs/pipeline/training/config.py
        - src/negobs/pipeline/training/darknet.py
        - src/negobs/pipeline/training/dataset.py
        - src/negobs/pipeline/training/detector.py
        - src/negobs/pipeline/training/distributed.py
        - src/negobs/pipeline/training/loss.py
        - src/negobs/pipeline/training/predict.py
        - src/negobs/pipeline/training/train.py
      params:
        - seed
        - train
      outs:
        - training/${item}/best.pt
        - training/${item}/last.pt
      metrics:
        - training/${item}/summary.json:
            cache: false
        - training/${item}/dvclive/metrics.json:
            cache: false
      plots:
        - training/${item}/dvclive/plots/metrics:
            cache: false
            x: step
  evaluate:
    foreach:
      - tinyyolo
      - resnet
      - densenet
    do:
      cmd: negobs evaluate --model ${item} --split data/splits/test.txt
      deps:
        - training/${item}/best.pt
        - data/splits/test.txt
        - data/images
        - labels/yolo
        # the negobs code it runs, file by file (tests/test_dvc_deps.py)
        - src/negobs/__init__.py
        - src/negobs/cli/__init__.py
        - src/negobs/cli/evaluate.py
        - src/negobs/cli/params.py
        - src/negobs/core/errors.py
        - src/negobs/core/imageio.py
        - src/negobs/core/io.py
        - src/negobs/core/params.py
        - src/negobs/deploy/localize/config.py
        - src/negobs/deploy/runtime/detector.py
        - src/negobs/deploy/runtime/letterbox.py
        - src/negobs/deploy/runtime/metadata.py
        - src/negobs/deploy/runtime/postprocess.py
        - src/negobs/labels/classes.py
        - src/negobs/labels/coco.py
        - src/negobs/labels/problems.py
        - src/negobs/labels/types.py
        - src/negobs/labels/yolo.py
        - src/negobs/pipeline/dataset.py
        - src/negobs/pipeline/evaluation/config.py
        - src/negobs/pipeline/evaluation/evaluate.py
        - src/negobs/pipeline/metrics.py
        - src/negobs/pipeline/training/anchors.py
        - src/negobs/pipeline/training/augment.py
        - src/negobs/pipeline/training/backbones.py
        - src/negobs/pipeline/training/checkpoint.py
        - src/negobs/pipeline/training/config.py
        - src/negobs/pipeline/training/darknet.py
        - src/negobs/pipeline/training/dataset.py
        - src/negobs/pipeline/training/detector.py
        - src/negobs/pipeline/training/distributed.py
        - src/negobs/pipeline/training/loss.py
        - src/negobs/pipeline/training/predict.py
        - src/negobs/pipeline/training/train.py
      params:
        - evaluate
        - localize.conf_threshold
      outs:
        - eval/${item}/predictions.json
      metrics:
        - eval/${item}/metrics.json:
            cache: false
      plots:
        # the raw PR curves (one row per step of recall), compared across models below
        - eval/${item}/pr_ap50.csv:
            cache: false
            x: recall
            y: precision
            title: ${item} PR curve, IoU 0.5 (test split)
        - eval/${item}/pr_ap70.csv:
            cache: false
            x: recall
            y: precision
            title: ${item} PR curve, IoU 0.7 (test split)
        - eval/${item}/pr_curve.png:
            cache: false
  compare:
    cmd: negobs compare --eval-dir eval
    deps:
      - eval/tinyyolo/metrics.json
      - eval/resnet/metrics.json
      - eval/densenet/metrics.json
      - eval/bench.json
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/evaluate.py
      - src/negobs/core/errors.py
      - src/negobs/core/io.py
      - src/negobs/deploy/runtime/detector.py
      - src/negobs/deploy/runtime/letterbox.py
      - src/negobs/deploy/runtime/metadata.py
      - src/negobs/deploy/runtime/postprocess.py
      - src/negobs/pipeline/evaluation/compare.py
      - src/negobs/reference/table_4_1_detectors.csv
    outs:
      - eval/compare.md:
          cache: false
      - eval/compare.csv:
          cache: false
    metrics:
      - eval/compare.json:
          cache: false
  export:
    foreach:
      - tinyyolo
      - resnet
      - densenet
    do:
      cmd: negobs export training/${item}/best.pt --out export/${item}.onnx
        --test data/splits/test.txt
      deps:
        - training/${item}/best.pt
        - data/splits/test.txt
        - data/images
        # the negobs code it runs, file by file (tests/test_dvc_deps.py)
        - src/negobs/__init__.py
        - src/negobs/cli/__init__.py
        - src/negobs/cli/export.py
        - src/negobs/cli/options.py
        - src/negobs/cli/params.py
        - src/negobs/core/errors.py
        - src/negobs/core/imageio.py
        - src/negobs/core/io.py
        - src/negobs/core/params.py
        - src/negobs/deploy/localize/config.py
        - src/negobs/deploy/runtime/detector.py
        - src/negobs/deploy/runtime/letterbox.py
        - src/negobs/deploy/runtime/media.py
        - src/negobs/deploy/runtime/metadata.py
        - src/negobs/deploy/runtime/postprocess.py
        - src/negobs/labels/classes.py
        - src/negobs/labels/problems.py
        - src/negobs/labels/types.py
        - src/negobs/labels/yolo.py
        - src/negobs/pipeline/dataset.py
        - src/negobs/pipeline/export/config.py
        - src/negobs/pipeline/export/nms_graph.py
        - src/negobs/pipeline/export/parity.py
        - src/negobs/pipeline/export/stage.py
        - src/negobs/pipeline/export/to_onnx.py
        - src/negobs/pipeline/training/backbones.py
        - src/negobs/pipeline/training/checkpoint.py
        - src/negobs/pipeline/training/config.py
        - src/negobs/pipeline/training/darknet.py
        - src/negobs/pipeline/training/detector.py
      params:
        - export
        - localize.conf_threshold
      outs:
        - export/${item}.onnx
      metrics:
        - export/${item}.parity.json:
            cache: false
  bench:
    cmd: negobs quantize export/tinyyolo.onnx --out export/tinyyolo.int8.onnx
      --calib data/splits/train.txt --test data/splits/test.txt --report eval/int8.json
      && negobs bench export/tinyyolo.onnx export/resnet.onnx export/densenet.onnx
      --int8-report eval/int8.json --out eval/bench.json
    deps:
      - export/tinyyolo.onnx
      - export/resnet.onnx
      - export/densenet.onnx
      - data/splits/train.txt
      - data/splits/test.txt
      - data/images
      - labels/yolo
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/export.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/cli/runtime.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/deploy/runtime/bench.py
      - src/negobs/deploy/runtime/detector.py
      - src/negobs/deploy/runtime/letterbox.py
      - src/negobs/deploy/runtime/media.py
      - src/negobs/deploy/runtime/metadata.py
      - src/negobs/deploy/runtime/postprocess.py
      - src/negobs/labels/classes.py
      - src/negobs/labels/coco.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/yolo.py
      - src/negobs/pipeline/dataset.py
      - src/negobs/pipeline/export/quantize.py
      - src/negobs/pipeline/metrics.py
    params:
      - bench
    outs:
      - export/tinyyolo.int8.onnx
      - eval/int8.json:
          cache: false
      - eval/bench.md:
          cache: false
    metrics:
      - eval/bench.json:
          cache: false
  localize:
    cmd: negobs synth rgbd --out data/rgbd
      && negobs localize evaluate data/rgbd --model export/tinyyolo.onnx --out eval/localize
      --fail-on-late
      && negobs localize reproduce --json eval/localize/reproduce.json
      --plot eval/localize/reproduce_errors.png
    deps:
      - export/tinyyolo.onnx
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/localize.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/cli/synth.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/deploy/camera/frames.py
      - src/negobs/deploy/camera/intrinsics.py
      - src/negobs/deploy/camera/mount.py
      - src/negobs/deploy/camera/stereo.py
      - src/negobs/deploy/geometry/cloud.py
      - src/negobs/deploy/geometry/config.py
      - src/negobs/deploy/geometry/hazards/__init__.py
      - src/negobs/deploy/geometry/hazards/evidence.py
      - src/negobs/deploy/geometry/hazards/map.py
      - src/negobs/deploy/geometry/hazards/params.py
      - src/negobs/deploy/geometry/hazards/path.py
      - src/negobs/deploy/geometry/imu.py
      - src/negobs/deploy/localize/config.py
      - src/negobs/deploy/localize/fusion.py
      - src/negobs/deploy/localize/points.py
      - src/negobs/deploy/runtime/detector.py
      - src/negobs/deploy/runtime/letterbox.py
      - src/negobs/deploy/runtime/metadata.py
      - src/negobs/deploy/runtime/postprocess.py
      - src/negobs/lab/localize/evaluate.py
      - src/negobs/lab/localize/reproduce.py
      - src/negobs/labels/classes.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/voc.py
      - src/negobs/labels/yolo.py
      - src/negobs/pipeline/synth/depth_noise.py
      - src/negobs/pipeline/synth/render.py
      - src/negobs/pipeline/synth/rgbd.py
      - src/negobs/reference/table_4_3_pothole_localisation.csv
    params:
      - seed
      - localize
      - hazards
      - mount
    outs:
      - data/rgbd
      - eval/localize/cases_given_boxes.json:
          cache: false
      - eval/localize/cases_end_to_end.json:
          cache: false
    metrics:
      - eval/localize/metrics.json:
          cache: false
      - eval/localize/reproduce.json:
          cache: false
    plots:
      - eval/localize/errors_given_boxes.png:
          cache: false
      - eval/localize/errors_end_to_end.png:
          cache: false
      - eval/localize/reproduce_errors.png:
          cache: false
  geometry:
    cmd: negobs synth geometry --out data/geometry
      && negobs geometry evaluate data/geometry --out eval/geometry
      && negobs geometry reproduce --json eval/geometry/reproduce.json
    deps:
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/geometry.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/cli/synth.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/deploy/camera/frames.py
      - src/negobs/deploy/camera/intrinsics.py
      - src/negobs/deploy/camera/mount.py
      - src/negobs/deploy/camera/stereo.py
      - src/negobs/deploy/geometry/cloud.py
      - src/negobs/deploy/geometry/config.py
      - src/negobs/deploy/geometry/edge.py
      - src/negobs/deploy/geometry/frame.py
      - src/negobs/deploy/geometry/hazards/__init__.py
      - src/negobs/deploy/geometry/hazards/evidence.py
      - src/negobs/deploy/geometry/hazards/map.py
      - src/negobs/deploy/geometry/hazards/params.py
      - src/negobs/deploy/geometry/hazards/path.py
      - src/negobs/deploy/geometry/imu.py
      - src/negobs/deploy/geometry/incline.py
      - src/negobs/lab/geometry/evaluate.py
      - src/negobs/lab/geometry/reproduce.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/voc.py
      - src/negobs/labels/yolo.py
      - src/negobs/pipeline/synth/depth_noise.py
      - src/negobs/pipeline/synth/depth_scenes.py
      - src/negobs/reference/table_5_1_incline_lab.csv
      - src/negobs/reference/table_5_2_incline_outdoor.csv
      - src/negobs/reference/table_6_1_curb_edge.csv
    params:
      - seed
      - geometry
      - hazards
      - mount
    outs:
      - data/geometry
      - eval/geometry/scenes.csv:
          cache: false
    metrics:
      - eval/geometry/metrics.json:
          cache: false
      - eval/geometry/reproduce.json:
          cache: false
    plots:
      - eval/geometry/angle_error.png:
          cache: false
      - eval/geometry/width_error.png:
          cache: false
      - eval/geometry/edge_error.png:
          cache: false
  ride:
    # the whole perception loop on a synthetic ride with exact truth (docs/ride.md), then the
    # held-out rides of ride.evaluate (detector off); exit 1 on a late STOP or warning or an
    # unsafe GO frame
    cmd: negobs synth ride --out data/ride
      && negobs synth ride --held-out --out data/ride_held_out
      && negobs ride data/ride --model export/tinyyolo.onnx --out eval/ride/run --quiet
      && negobs ride evaluate data/ride --ride eval/ride/run --out eval/ride
      --held-out data/ride_held_out --fail-on-unsafe
    deps:
      - export/tinyyolo.onnx
      # the negobs code it runs, file by file (tests/test_dvc_deps.py)
      - src/negobs/__init__.py
      - src/negobs/cli/__init__.py
      - src/negobs/cli/options.py
      - src/negobs/cli/params.py
      - src/negobs/cli/ride.py
      - src/negobs/cli/synth.py
      - src/negobs/core/errors.py
      - src/negobs/core/imageio.py
      - src/negobs/core/io.py
      - src/negobs/core/params.py
      - src/negobs/deploy/camera/align.py
      - src/negobs/deploy/camera/frames.py
      - src/negobs/deploy/camera/intrinsics.py
      - src/negobs/deploy/camera/mount.py
      - src/negobs/deploy/camera/playback.py
      - src/negobs/deploy/camera/stereo.py
      - src/negobs/deploy/geometry/cloud.py
      - src/negobs/deploy/geometry/config.py
      - src/negobs/deploy/geometry/edge.py
      - src/negobs/deploy/geometry/frame.py
      - src/negobs/deploy/geometry/hazards/__init__.py
      - src/negobs/deploy/geometry/hazards/evidence.py
      - src/negobs/deploy/geometry/hazards/map.py
      - src/negobs/deploy/geometry/hazards/params.py
      - src/negobs/deploy/geometry/hazards/path.py
      - src/negobs/deploy/geometry/imu.py
      - src/negobs/deploy/geometry/incline.py
      - src/negobs/deploy/localize/config.py
      - src/negobs/deploy/localize/fusion.py
      - src/negobs/deploy/localize/points.py
      - src/negobs/deploy/ride/annotate.py
      - src/negobs/deploy/ride/blind.py
      - src/negobs/deploy/ride/channels.py
      - src/negobs/deploy/ride/decide.py
      - src/negobs/deploy/ride/hazards.py
      - src/negobs/deploy/ride/loop.py
      - src/negobs/deploy/ride/sources.py
      - src/negobs/deploy/ride/stages.py
      - src/negobs/deploy/runtime/detector.py
      - src/negobs/deploy/runtime/letterbox.py
      - src/negobs/deploy/runtime/media.py
      - src/negobs/deploy/runtime/metadata.py
      - src/negobs/deploy/runtime/postprocess.py
      - src/negobs/lab/ride/evaluate.py
      - src/negobs/labels/classes.py
      - src/negobs/labels/problems.py
      - src/negobs/labels/types.py
      - src/negobs/labels/voc.py
      - src/negobs/labels/yolo.py
      - src/negobs/pipeline/synth/depth_noise.py
      - src/negobs/pipeline/synth/depth_scenes.py
      - src/negobs/pipeline/synth/render.py
      - src/negobs/pipeline/synth/rgbd.py
      - src/negobs/pipeline/synth/ride.py
      - src/negobs/pipeline/synth/road.py
    params:
      - seed
      - ride
      - hazards
      - geometry
      - localize
      - mount
    outs:
      - data/ride
      - data/ride_held_out
      - eval/ride/run
      - eval/ride/held_out
    metrics:
      - eval/ride/metrics.json:
          cache: false
      - eval/ride/held_out.json:
          cache: false
    plots:
      - eval/ride/timeline.png:
          cache: false
plots:
  # the detectors' PR curves in one chart per IoU (written by the evaluate stage)
  - PR curves, IoU 0.5 (test split):
      x: recall
      y:
        eval/tinyyolo/pr_ap50.csv: precision
        eval/resnet/pr_ap50.csv: precision
        eval/densenet/pr_ap50.csv: precision
  - PR curves, IoU 0.7 (test split):
      x: recall
      y:
        eval/tinyyolo/pr_ap70.csv: precision
        eval/resnet/pr_ap70.csv: precision
        eval/densenet/pr_ap70.csv: precision
