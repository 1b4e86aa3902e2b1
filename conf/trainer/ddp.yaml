# Multi-GPU / multi-node data parallel training (one process per device).
#   one node, all GPUs:   python -m selfsup_geo.train trainer=ddp
#   CPU check (gloo):     python -m selfsup_geo.train trainer=ddp trainer.accelerator=cpu trainer.devices=2
#   torchrun / SLURM:     see docs/training.md
defaults:
  - gpu
  - _self_

strategy: ddp
devices: auto
num_nodes: 1
sync_batchnorm: true
use_distributed_sampler: true
