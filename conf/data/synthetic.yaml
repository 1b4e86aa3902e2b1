# The embedded synthetic street world (docs/data.md): procedural KITTI-like drives rendered on the fly, with exact
# depth, normals and poses. Needs no download; every sample is a pure function of (seed, split, index).
_target_: selfsup_geo.data.SyntheticDataModule
height: 128
width: 416
batch_size: 4
num_workers: 2          # > 0 uses persistent workers; a sample costs about 0.025 s of one core at 128x416 to render
                        # with the numba kernels ([kernels] extra), 0.045 s without (AMD EPYC VM)
num_train: 2000
num_val: 64
num_test: 200
seed: 0
augment: true           # photometric jitter on the training split (same colour map for all four images)
sensor_effects: true    # per-image exposure gain and Gaussian noise, all splits
noise_std: 0.01
exposure_jitter: 0.05   # gain in [1 - j, 1 + j]
frames_per_scene: 1     # consecutive samples per drive; 1 = a new street every sample
num_prev_frames: 1      # previous stereo pairs per sample (t-1 only)
# Moving cars (docs/data.md, "Moving cars"): p in [0, 1]; each driving lane of a street moves with probability p and
# with probability p a lead car moves with the camera; adds moving_mask, moving_id, scene_flow to the batch.
# 0: the static world, samples bit for bit as without the option. Try 0.5 to measure motion handling.
moving_cars: 0.0
# Textureless surfaces (docs/data.md, "Textureless surfaces"): the share in [0, 1] of the surfaces (each primitive on
# its own) painted in one flat colour. 0: the textured world, samples bit for bit as without the option.
plain_share: 0.0
# The right images of the previous frames (image_prev_stereo): part of the paper's training instance, read by none of
# its six terms (L_P warps I_R^t and I_L^{t-1}). false: not rendered, a quarter less rendering and image bytes per
# sample, every other tensor bit for bit the same. true for a term of your own that reads them.
prev_stereo: false
# The depth and normals of the previous frames (depth_gt_prev, normals_gt_prev): read by no loss term, metric or
# evaluation, and 39% of a sample's bytes as float32 maps (cache, shared memory, device). false: left out, every other
# tensor bit for bit the same. true to use them in a term or metric of your own.
prev_ground_truth: false
# The depth and normals at t in the training split (depth_gt, normals_gt): read in training only by the bounds and
# the supervised terms, and 64% of a training sample's bytes. auto: delivered when the model's loss reads them
# (SelfSupGeoModule.training_inputs; a subclass that adds losses of its own gets them), otherwise left out, every
# other tensor bit for bit the same. true / false: always / never. Validation and test always have them.
train_ground_truth: auto
# The loss on the test split (test/loss and its terms): it needs every view of a sample, the test metrics only the left
# image at t. false: the test split renders that one view (a third of its rendering, no loss pass), the metrics bit for
# bit the same. true to log the test loss.
test_loss: false
pin_memory: null        # null: pin when CUDA is available
# Render cache (docs/data.md, "Render cache"): each sample is rendered once and read back by every later run, sweep
# job and worker; bit for bit the same tensors. Size: see cache_codec below.
# The directory is $SELFSUP_GEO_CACHE if set (empty: no cache), else ~/.cache/selfsup_geo/render; null: no cache.
cache_dir: ${oc.env:SELFSUP_GEO_CACHE,'~/.cache/selfsup_geo/render'}
# How an entry is stored: raw (the arrays' bytes: 0.48 MB per training sample at 128x416 with the options above, 0.96 GB
# per 2000; 1.33 MB with the truth at t, as validation and test have it; nothing to decode; with 8-bit transfer and
# packed batches a training batch's data is about 1% of the step's CPU) or compressed (PNG images, zlib floats: 0.29 MB,
# 0.57 GB per 2000 training samples; 0.44 MB with the truth; about 1.5x the CPU per read).
# Each codec has its own entries, so switching re-renders once.
cache_codec: raw
# The training split's images leave the workers as 8-bit bytes with their colour map, and the datamodule's
# on_after_batch_transfer makes them float images on the device (selfsup_geo/data/images.py): a quarter of the bytes through shared memory and to
# the GPU, and the conversion off the workers. false: float images from the workers (what iterating the loader
# yourself gives without calling selfsup_geo.data.finish_images).
transfer_8bit: true
# Each stage of the trainer (fit, validate, test) first renders what it will read into the render cache, with
# one process per usable CPU (prefill_workers: null; a number sets them) and nothing else running, then reads it
# back: on a CPU the rendering workers otherwise share the cores with the step (docs/data.md, "Filling the cache
# first"). Needs cache_dir; false renders in the DataLoader workers as the samples are read.
prefill: true
prefill_workers: null
