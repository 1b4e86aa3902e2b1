"""Where does the fronto-parallel plane explain a trained depth better than NormalNet's plane, and is it right there?

    python benchmarks/plane_winners.py RUN_OR_CKPT [RUN_OR_CKPT ...] [--size 64x208] [--images 96] [--csv out.csv]

L_DN's ``plane_alternatives: [fronto_parallel]`` (docs/losses.md, "Plane hypotheses") picks, per neighbour pair,
whichever plane predicts the neighbour's inverse depth better. The same choice could teach NormalNet: where the
fixed plane wins, (0, 0, -1) is the self-supervised evidence for the normal. That is worth building only if the
choice finds the true fronto-parallel surfaces (where NormalNet is 80 degrees off) without claiming the tilted
ones (where it is about 30 off). For each checkpoint this measures, over the first ``--images`` test images:

- the share of pixels where the fronto-parallel plane wins, on the true fronto-parallel and on the tilted surfaces
  (a pixel wins when it wins for both of its neighbours, right and below, or by a majority vote over a
  (2r+1)^2 window of the per-pair wins, ``--vote-radii``);
- NormalNet's mean error, and that of NormalNet with (0, 0, -1) put in wherever the plane wins: what a teacher made
  of the choice could at best give NormalNet, by region.
"""

from __future__ import annotations

import argparse
import csv

import torch
import torch.nn.functional as F
from _test_images import add_arguments, checkpoint_of, scored_batches, test_datamodule
from kornia.filters import box_blur

from selfsup_geo.benchmark.rescore import load_for_scoring
from selfsup_geo.eval.metrics import angular_error_deg
from selfsup_geo.losses.depth_normal import PLANE_ALTERNATIVES, plane_prediction_errors

FRONTO = PLANE_ALTERNATIVES["fronto_parallel"]
REGIONS = ("all", "tilted", "fronto", "near", "far", "low_texture")


def fronto_wins(inv_depth: torch.Tensor, normals: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """(B, 2, H, W) float: 1 where the fronto-parallel plane predicts the right (channel 0) / lower (1) neighbour's
    inverse depth better than N's plane; 0.5 where the pixel has no such neighbour (last column / row)."""
    plane = inv_depth.new_tensor(FRONTO).view(1, 3, 1, 1)
    net_right, net_below = plane_prediction_errors(inv_depth, normals, K)
    fp_right, fp_below = plane_prediction_errors(inv_depth, plane, K)
    right = F.pad((fp_right < net_right).float(), (0, 1, 0, 0), value=0.5)
    below = F.pad((fp_below < net_below).float(), (0, 0, 0, 1), value=0.5)
    return torch.cat([right, below], 1)


def winner_masks(wins: torch.Tensor, vote_radii) -> dict[str, torch.Tensor]:
    """{rule: (B, 1, H, W) bool}: ``both`` (every neighbour the pixel has; the padding's 0.5 stands for none),
    ``vote_r<r>`` (mean of the pair wins over a window above one half)."""
    rules = {"both": wins.amin(1, keepdim=True) > 0.25}
    for r in vote_radii:
        k = 2 * r + 1
        rules[f"vote_r{r}"] = box_blur(wins.mean(1, keepdim=True), (k, k), border_type="replicate") > 0.5
    return rules


def measure(module, datamodule, images: int, vote_radii, min_depth=0.1, max_depth=80.0):
    """{rule: {quantity: value}} summed over the test images, then normalised."""
    sums: dict[str, dict[str, list[float]]] = {}

    def add(rule, key, values, mask):
        entry = sums.setdefault(rule, {})
        s = entry.setdefault(key, [0.0, 0])
        s[0] += float(values[mask].sum())
        s[1] += int(mask.sum())

    for batch, pred, depth, _, masks in scored_batches(module, datamodule, images, min_depth, max_depth):
        normals, truth = pred["normals"].float(), batch["normals_gt"].float()
        err_net = angular_error_deg(truth, normals, dim=1).unsqueeze(1)
        for region in REGIONS:
            add("NormalNet", f"err_{region}", err_net, masks[region])
        for rule, won in winner_masks(fronto_wins(1.0 / depth, normals, batch["K"].float()), vote_radii).items():
            fused = torch.where(won, normals.new_tensor(FRONTO).view(1, 3, 1, 1), normals)
            err = angular_error_deg(truth, fused, dim=1).unsqueeze(1)
            for region in REGIONS:
                add(rule, f"wins_{region}", won.float(), masks[region])
                add(rule, f"err_{region}", err, masks[region])
    return {rule: {k: v[0] / max(v[1], 1) for k, v in e.items()} for rule, e in sums.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser, images=96)
    parser.add_argument("--vote-radii", type=int, nargs="*", default=[1, 2, 4])
    args = parser.parse_args()
    datamodule, height, width = test_datamodule(args)
    rows = []
    columns = [f"wins_{r}" for r in ("tilted", "fronto")] + [f"err_{r}" for r in REGIONS]
    print(f"first {args.images} test images at {height}x{width}: share of pixels where the fronto-parallel plane "
          f"wins, and the mean angular error (deg) with (0, 0, -1) put in there")
    print("run".ljust(40) + "rule".rjust(10) + "".join(f"{c:>14}" for c in columns))
    for run in args.runs:
        module = load_for_scoring(checkpoint_of(run))[0]
        for rule, values in measure(module, datamodule, args.images, args.vote_radii).items():
            rows.append({"run": run, "rule": rule, **values})
            print(run[-40:].ljust(40) + rule.rjust(10) +
                  "".join(f"{values[c]:14.3f}" if c in values else " " * 14 for c in columns))
    if args.csv:
        fields = ["run", "rule", *dict.fromkeys(k for r in rows for k in r if k not in ("run", "rule"))]
        with args.csv.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
