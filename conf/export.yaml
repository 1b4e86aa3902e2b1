# python -m selfsup_geo.export ckpt_path=<run>/checkpoints/last.ckpt format=onnx|torchscript [output=<folder>]
# DepthNet and NormalNet (finest scale) and PoseNet as files with dynamic batch, height and width, each checked
# against PyTorch after export. See docs/usage.md.
defaults:
  - override hydra/job_logging: stdout   # log to the terminal only; the output folder gets the manifest
  - _self_

ckpt_path: ???
format: onnx        # onnx (onnxruntime, TensorRT, ...) or torchscript (torch.jit.load, LibTorch)
output: null        # folder; null: <run dir>/export for <run dir>/checkpoints/*.ckpt
nets: null          # subset of [depth, normal, pose]; null: every net the model has
opset: 18           # ONNX opset
# Example input size of the export; null: the checkpoint's training size (data.height / data.width).
height: null
width: null
parity:
  tolerance: 1.0e-4 # max |exported - PyTorch| allowed on any output
  sizes: null       # [[batch, height, width], ...], two resolutions at least; null: [1, H, W] and [2, 1.5H+3, 1.5W+5]
  seed: 0

hydra:
  run:
    dir: .
  output_subdir: null
  job_logging:
    formatters:
      simple:
        format: "[%(levelname)s] %(message)s"
