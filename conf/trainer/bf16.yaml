# Mixed precision: nets run in bfloat16 under autocast; the loss is computed in float32
# (model.loss_in_float32). Use on GPUs with bf16 (Ampere and newer); also runs on CPU.
defaults:
  - gpu
  - _self_

precision: bf16-mixed
