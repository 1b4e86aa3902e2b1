# python -m selfsup_geo.predict ckpt_path=<run>/checkpoints/last.ckpt input=<image | folder | video> output=<folder>
# Depth (.npy metres, coloured .png) and normals for every frame, optionally a coloured point cloud (.ply).
# See docs/usage.md.
defaults:
  - override hydra/job_logging: stdout   # log to the terminal only; the outputs folder gets predict_config.yaml
  - _self_

ckpt_path: ???
input: ???          # an image, a folder of images (not recursive) or a video (.mp4, .avi, ...)
output: ???         # folder for the results (created)
# Camera intrinsics at the INPUT image's size (used for the point cloud and recorded in predictions.json):
# a 3x3 text file, a KITTI calib file (P_rect_02 of calib_cam_to_cam.txt, or P2 of an odometry calib.txt), or
# [fx, fy, cx, cy] in pixels. null: KITTI's normalised intrinsics at each image's size, with a warning.
intrinsics: null
# Size the nets run at; null: the checkpoint's training size (data.height / data.width of its run).
height: null
width: null
batch_size: 4
device: auto        # auto (CUDA when available), cpu, cuda, cuda:N
progress: true      # rich progress bar
keep_freed_memory: true   # glibc keeps freed memory for the next batch (as training; selfsup_geo/allocator.py)
kernels: auto             # numba CPU kernels where numba imports, else torch (as training; selfsup_geo/kernels)
save:
  npy: true         # <name>_depth.npy (H, W) metres and <name>_normals.npy (H, W, 3), float32, input size
  depth_png: true   # <name>_depth.png, coloured by inverse depth, with a colour bar in metres
  normals_png: true # <name>_normals.png, RGB = ((1 + x) / 2, (1 - y) / 2, (1 - z) / 2)
  ply: false        # <name>.ply coloured point cloud X = D(p) K^-1 p
colormap: magma     # magma, inferno, turbo, viridis, plasma
# Colour range of the depth pictures, [min, max] metres; null: each frame's 2nd-98th percentile.
# Fix it for videos so that colours mean the same depth in every frame.
depth_range: null
ply:
  binary: true      # binary little-endian (compact) or ASCII
  max_depth: 80.0   # drop farther points (sky is predicted very far); null keeps every pixel
  stride: 1         # keep every stride-th pixel in u and v

hydra:
  run:
    dir: .
  output_subdir: null
  job_logging:
    formatters:
      simple:
        format: "[%(levelname)s] %(message)s"
