import math

import pytest
import torch
import torch.nn.functional as F
from _analytic import kitti_like_K, plane_sequence

from selfsup_geo.geometry import pose_vec_to_mat, rotate_normals
from selfsup_geo.losses import (
    DepthNormalConsistency,
    DepthTemporalConsistency,
    InverseDepthCurvature,
    InverseDepthSmoothness,
    NormalDirection,
    NormalSmoothness,
    NormalTemporalConsistency,
    PhotometricLoss,
)
from selfsup_geo.losses import functional as LF


@pytest.fixture(scope="module")
def scene():
    return plane_sequence()


def _tilted(normals: torch.Tensor, deg: float) -> torch.Tensor:
    R = pose_vec_to_mat(torch.tensor([[0, 0, 0, math.radians(deg), 0, 0]], dtype=normals.dtype))
    return rotate_normals(normals, R)


# ---- L_DN -------------------------------------------------------------------------------------------------

def test_depth_normal_zero_for_exact_plane(scene):
    s = scene
    assert LF.depth_normal_consistency(s["inv_depth"], s["normals"], s["K"], s["image"]) < 1e-6
    assert LF.depth_normal_consistency(s["inv_depth_prev"], s["normals_prev"], s["K"], s["image_prev"]) < 1e-6


def test_depth_normal_grows_when_depth_or_normal_is_perturbed(scene):
    s = scene
    base = LF.depth_normal_consistency(s["inv_depth"], s["normals"], s["K"], s["image"])
    noisy = s["inv_depth"] * (1 + 0.05 * torch.randn_like(s["inv_depth"]))
    assert LF.depth_normal_consistency(noisy, s["normals"], s["K"], s["image"]) > 100 * base + 1e-4
    tilted = _tilted(s["normals"], 10.0)
    assert LF.depth_normal_consistency(s["inv_depth"], tilted, s["K"], s["image"]) > 100 * base + 1e-4


def test_depth_normal_reduces_to_inverse_depth_smoothness_for_fronto_normals():
    torch.manual_seed(0)
    inv = torch.rand(2, 1, 20, 30, dtype=torch.float64)
    image = torch.rand(2, 3, 20, 30, dtype=torch.float64)
    K = kitti_like_K(20, 30, batch=2)
    fronto = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).view(1, 3, 1, 1).expand(2, 3, 20, 30)
    for alpha, beta in [(1.0, 1.0), (3.0, 0.5)]:
        ldn = LF.depth_normal_consistency(inv, fronto, K, image, alpha=alpha, beta=beta)
        smooth = LF.inverse_depth_smoothness(inv, image, alpha=alpha, beta=beta)
        assert torch.allclose(ldn, smooth, rtol=1e-12, atol=1e-15)
        assert smooth > 0.1  # not a trivial agreement of zeros


def test_depth_normal_edge_weight_lowers_the_cost_at_image_edges():
    K = kitti_like_K(16, 16)
    inv = torch.zeros(1, 1, 16, 16, dtype=torch.float64)
    inv[..., 8:] = 0.5  # a depth step between columns 7 and 8
    flat = torch.full((1, 3, 16, 16), 0.5, dtype=torch.float64)
    edge = flat.clone()
    edge[..., 8:] = 1.0  # an image edge at the same place
    n = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).view(1, 3, 1, 1).expand(1, 3, 16, 16)
    assert LF.depth_normal_consistency(inv, n, K, edge) < 0.9 * LF.depth_normal_consistency(inv, n, K, flat)


# ---- L_N, L_NS ---------------------------------------------------------------------------------------------

def test_normal_direction_zero_for_true_normals_and_large_for_flipped(scene):
    s = scene
    # The whole map, borders included, agrees: the mean cross product is exact on a plane.
    assert LF.normal_direction(s["normals"], s["inv_depth"], s["K"]) < 1e-8
    flipped = LF.normal_direction(-s["normals"], s["inv_depth"], s["K"])
    assert torch.isclose(flipped, torch.tensor(2.0, dtype=torch.float64), atol=1e-6)  # ||2N||^2 / 2


def test_normal_smoothness_zero_for_constant_normals_and_edge_aware(scene):
    s = scene
    assert LF.normal_smoothness(s["normals"], s["image"]) == 0
    step = s["normals"].clone()
    step[..., 48:] = _tilted(s["normals"], 30.0)[..., 48:]
    flat_image = torch.full_like(s["image"], 0.5)
    edge_image = flat_image.clone()
    edge_image[..., 48:] = 1.0
    on_flat = LF.normal_smoothness(step, flat_image)
    assert on_flat > 0
    assert LF.normal_smoothness(step, edge_image) < on_flat * math.exp(-0.4)


# ---- inverse-depth curvature (beyond the paper) ------------------------------------------------------------

def _plane_inv_depth(normal, d, K, H, W):
    """1 / z of the plane n . X = d on the pixel grid: n . K^-1 p / d (affine in the pixel)."""
    ys, xs = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    rays = torch.linalg.inv(K[0]) @ torch.stack([xs, ys, torch.ones_like(xs)]).reshape(3, -1)
    return (torch.tensor(normal, dtype=torch.float64) @ rays / d).reshape(1, 1, H, W)


@pytest.mark.parametrize("normal", [(0.0, 0.0, -1.0), (0.0, -0.8, -0.6), (0.6, 0.0, -0.8), (0.48, -0.6, -0.64)])
def test_curvature_is_zero_on_every_plane_and_first_order_smoothness_only_on_fronto(normal):
    H, W = 24, 40
    K = kitti_like_K(H, W)
    inv = -_plane_inv_depth(normal, 8.0, K, H, W)  # planes facing the camera (n_z < 0) in front of it
    assert (inv > 0).all()
    image = torch.rand(1, 3, H, W, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    assert LF.inverse_depth_curvature(inv, image) < 1e-12
    first = LF.inverse_depth_smoothness(inv, image)
    assert (first < 1e-12) if normal == (0.0, 0.0, -1.0) else (first > 1e-4)


def test_curvature_values_of_known_fields_and_its_edge_weight():
    ys, xs = torch.meshgrid(torch.arange(10, dtype=torch.float64), torch.arange(12, dtype=torch.float64),
                            indexing="ij")
    flat = torch.full((1, 3, 10, 12), 0.5, dtype=torch.float64)
    # d_xx of x^2 is 2, of x*y the mixed derivative is 1 (counted twice), of y^2 d_yy is 2: each field gives 2.
    for field in (xs**2, xs * ys, ys**2):
        assert torch.isclose(LF.inverse_depth_curvature(field[None, None], flat), torch.tensor(2.0, dtype=torch.float64))
    bend = (xs - 5.5).abs()[None, None]  # a crease between columns 5 and 6
    edge = flat.clone()
    edge[..., 6:] = 1.0
    assert LF.inverse_depth_curvature(bend, edge) < 0.9 * LF.inverse_depth_curvature(bend, flat)
    out = InverseDepthCurvature()(inv_depth=bend, image=flat)
    assert out.map.shape == (1, 1, 10, 12) and out.map[..., 0, :].abs().sum() == 0  # the border is not scored
    with pytest.raises(ValueError, match="at least 3x3"):
        LF.inverse_depth_curvature(torch.rand(1, 1, 2, 12), torch.rand(1, 3, 2, 12))


# ---- temporal ---------------------------------------------------------------------------------------------

def test_temporal_terms_zero_for_consistent_pair(scene):
    s = scene
    ldc = LF.depth_temporal_consistency(s["inv_depth"], s["inv_depth_prev"], s["T_t_to_prev"], s["K"])
    lnc = LF.normal_temporal_consistency(s["normals"], s["normals_prev"], s["inv_depth"], s["T_t_to_prev"], s["K"])
    assert ldc < 1e-5  # only bilinear interpolation of 1/z between pixel centres
    assert lnc < 1e-12


@pytest.mark.parametrize("wrong", ["inverse", "translation", "rotation"])
def test_temporal_terms_detect_a_wrong_pose(scene, wrong):
    s = scene
    T = s["T_t_to_prev"]
    if wrong == "inverse":
        bad = torch.linalg.inv(T)
    elif wrong == "translation":
        bad = T.clone()
        bad[:, 2, 3] += 0.3
    else:
        bad = pose_vec_to_mat(torch.tensor([[0, 0, 0, 0.0, 0.05, 0.0]], dtype=torch.float64)) @ T
    ldc = LF.depth_temporal_consistency(s["inv_depth"], s["inv_depth_prev"], bad, s["K"])
    assert ldc > 1e-3
    if wrong != "translation":  # a translation does not change directions
        lnc = LF.normal_temporal_consistency(s["normals"], s["normals_prev"], s["inv_depth"], bad, s["K"])
        assert lnc > 1e-2


def test_normal_temporal_uses_the_inverse_rotation(scene):
    s = scene
    # Moving the t-1 normals with R instead of R^-1 must be caught: feed normals left in frame t-1's rotation.
    R2 = s["T_t_to_prev"] @ s["T_t_to_prev"]
    wrong_prev = rotate_normals(s["normals"], R2)
    lnc = LF.normal_temporal_consistency(s["normals"], wrong_prev, s["inv_depth"], s["T_t_to_prev"], s["K"])
    assert lnc > 1e-2


# ---- photometric --------------------------------------------------------------------------------------------

def test_photometric_low_for_true_depth_and_pose(scene):
    s = scene
    term = PhotometricLoss()
    true = term(image=s["image"], inv_depth=s["inv_depth"], K=s["K"], image_stereo=s["image_stereo"],
                T_stereo=s["T_stereo"], image_prev=s["image_prev"], T_t_to_prev=s["T_t_to_prev"]).loss
    assert true < 0.01
    wrong = term(image=s["image"], inv_depth=s["inv_depth"] * 1.5, K=s["K"], image_stereo=s["image_stereo"],
                 T_stereo=s["T_stereo"], image_prev=s["image_prev"], T_t_to_prev=s["T_t_to_prev"]).loss
    assert wrong > 3 * true


def test_photometric_is_the_sum_of_stereo_and_temporal_halves(scene):
    s = scene
    args = {"image": s["image"], "inv_depth": s["inv_depth"] * 1.3, "K": s["K"], "image_stereo": s["image_stereo"],
                "T_stereo": s["T_stereo"], "image_prev": s["image_prev"], "T_t_to_prev": s["T_t_to_prev"]}
    both = PhotometricLoss()(**args)
    stereo = PhotometricLoss(temporal=False)(**args)
    temporal = PhotometricLoss(stereo=False)(**args)
    assert torch.allclose(both.loss, stereo.loss + temporal.loss)
    assert both.map.shape == (1, 1, 32, 96)


def test_photometric_ssim_mix():
    torch.manual_seed(0)
    a = torch.rand(1, 3, 16, 16, dtype=torch.float64)
    valid = torch.ones(1, 1, 16, 16, dtype=torch.bool)
    assert LF.photometric_loss(a, a, valid, ssim_weight=0.85) < 1e-6
    l1 = LF.photometric_loss(a, a.flip(-1), valid)
    mixed = LF.photometric_loss(a, a.flip(-1), valid, ssim_weight=0.85)
    assert mixed > 0 and not torch.isclose(mixed, l1)


def test_photometric_needs_its_inputs(scene):
    with pytest.raises(KeyError, match="image_prev"):
        PhotometricLoss()(image=scene["image"], inv_depth=scene["inv_depth"], K=scene["K"],
                          image_stereo=scene["image_stereo"], T_stereo=scene["T_stereo"])


# ---- every term: gradcheck, function == module, extreme inputs ------------------------------------------------

def _small_inputs(dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    B, H, W = 1, 6, 8
    return {
        "image": torch.rand(B, 3, H, W, generator=g, dtype=dtype),
        "image_stereo": torch.rand(B, 3, H, W, generator=g, dtype=dtype),
        "image_prev": torch.rand(B, 3, H, W, generator=g, dtype=dtype),
        "K": kitti_like_K(H, W, dtype=dtype),
        "T_stereo": torch.eye(4, dtype=dtype)[None] + torch.tensor([[[0, 0, 0, -0.54]] + [[0] * 4] * 3], dtype=dtype),
        "inv_depth": 0.2 + 0.3 * torch.rand(B, 1, H, W, generator=g, dtype=dtype),
        "inv_depth_prev": 0.2 + 0.3 * torch.rand(B, 1, H, W, generator=g, dtype=dtype),
        "normals": F.normalize(torch.randn(B, 3, H, W, generator=g, dtype=dtype), dim=1),
        "normals_prev": F.normalize(torch.randn(B, 3, H, W, generator=g, dtype=dtype), dim=1),
        "pose_vec": torch.tensor([[0.013, 0.011, -0.05, 0.007, 0.012, -0.004]], dtype=dtype),
    }


TERMS = {
    "photometric": (PhotometricLoss(), ("inv_depth", "pose_vec")),
    "photometric_ssim": (PhotometricLoss(ssim_weight=0.85), ("inv_depth", "pose_vec")),
    "depth_normal": (DepthNormalConsistency(), ("inv_depth", "normals")),
    "normal_direction": (NormalDirection(), ("normals", "inv_depth")),
    "normal_smoothness": (NormalSmoothness(), ("normals",)),
    "inv_depth_smoothness": (InverseDepthSmoothness(), ("inv_depth",)),
    "inv_depth_curvature": (InverseDepthCurvature(), ("inv_depth",)),
    "depth_temporal": (DepthTemporalConsistency(), ("inv_depth", "inv_depth_prev", "pose_vec")),
    "normal_temporal": (NormalTemporalConsistency(), ("normals", "normals_prev", "inv_depth", "pose_vec")),
}


def _call(term, inputs):
    import inspect

    inputs = dict(inputs)
    inputs["T_t_to_prev"] = pose_vec_to_mat(inputs.pop("pose_vec"))
    names = inspect.signature(term.forward).parameters
    return term(**{k: v for k, v in inputs.items() if k in names})


@pytest.mark.parametrize("name", TERMS)
def test_gradcheck_float64(name):
    term, wrt = TERMS[name]
    inputs = _small_inputs()

    def fn(*tensors):
        return _call(term, {**inputs, **dict(zip(wrt, tensors))}).loss

    tensors = tuple(inputs[k].clone().requires_grad_(True) for k in wrt)
    assert torch.autograd.gradcheck(fn, tensors, atol=1e-6, rtol=1e-4)


FUNCTIONAL = {
    "depth_normal": lambda s: LF.depth_normal_consistency(s["inv_depth"], s["normals"], s["K"], s["image"]),
    "normal_direction": lambda s: LF.normal_direction(s["normals"], s["inv_depth"], s["K"]),
    "normal_smoothness": lambda s: LF.normal_smoothness(s["normals"], s["image"]),
    "inv_depth_smoothness": lambda s: LF.inverse_depth_smoothness(s["inv_depth"], s["image"]),
    "inv_depth_curvature": lambda s: LF.inverse_depth_curvature(s["inv_depth"], s["image"]),
    "depth_temporal": lambda s: LF.depth_temporal_consistency(s["inv_depth"], s["inv_depth_prev"],
                                                              pose_vec_to_mat(s["pose_vec"]), s["K"]),
    "normal_temporal": lambda s: LF.normal_temporal_consistency(s["normals"], s["normals_prev"], s["inv_depth"],
                                                                pose_vec_to_mat(s["pose_vec"]), s["K"]),
}


@pytest.mark.parametrize("name", FUNCTIONAL)
def test_function_equals_module(name):
    inputs = _small_inputs(seed=3)
    assert torch.equal(FUNCTIONAL[name](inputs), _call(TERMS[name][0], inputs).loss)


def _extreme_cases():
    base = _small_inputs(dtype=torch.float32)
    zero_inv = dict(base, inv_depth=torch.zeros_like(base["inv_depth"]),
                    inv_depth_prev=torch.zeros_like(base["inv_depth"]))
    tiny_normals = dict(base, normals=base["normals"] * 1e-12, normals_prev=base["normals_prev"] * 1e-12)
    behind = dict(base, pose_vec=torch.tensor([[0.0, 0.0, -1e4, 0.0, 0.0, 0.0]]))  # every pixel invalid
    wild = dict(base, pose_vec=torch.tensor([[50.0, -80.0, 30.0, 3.0, -2.5, 1.0]]),
                inv_depth=torch.full_like(base["inv_depth"], 1e3))
    no_texture = dict(base, image=torch.full_like(base["image"], 0.5))
    return {"zero_inv_depth": zero_inv, "tiny_normals": tiny_normals, "all_invalid": behind,
            "extreme_pose": wild, "no_texture": no_texture}


@pytest.mark.parametrize("case", list(_extreme_cases()))
@pytest.mark.parametrize("name", TERMS)
def test_finite_for_extreme_inputs(name, case):
    term, wrt = TERMS[name]
    inputs = _extreme_cases()[case]
    leaves = {k: inputs[k].clone().requires_grad_(True) for k in wrt}
    out = _call(term, {**inputs, **leaves})
    assert torch.isfinite(out.loss)
    out.loss.backward()
    for k, leaf in leaves.items():
        assert torch.isfinite(leaf.grad).all(), k
    if out.map is not None:
        assert torch.isfinite(out.map).all()


def test_all_invalid_gives_zero_warp_losses():
    inputs = _extreme_cases()["all_invalid"]
    for name in ("photometric", "depth_temporal", "normal_temporal"):
        term = TERMS[name][0] if name != "photometric" else PhotometricLoss(stereo=False)
        assert _call(term, inputs).loss == 0


def test_bad_shapes_give_clear_errors(scene):
    with pytest.raises(ValueError, match="normals must have shape"):
        LF.depth_normal_consistency(scene["inv_depth"], scene["normals"][:, :2], scene["K"], scene["image"])
    with pytest.raises(ValueError, match="share batch size, height and width"):
        LF.normal_smoothness(scene["normals"], scene["image"][..., :10])


def test_depth_normal_gradient_scale_scales_only_the_normals_gradient(scene):
    from selfsup_geo.losses import DepthNormalConsistency

    def grads(scale):
        inv = (scene["inv_depth"] + 0.01 * torch.rand(scene["inv_depth"].shape, generator=torch.Generator().manual_seed(0), dtype=scene["inv_depth"].dtype)
               ).requires_grad_()
        normals = scene["normals"].clone().requires_grad_()
        out = DepthNormalConsistency(normal_gradient_scale=scale)(inv_depth=inv, normals=normals, K=scene["K"],
                                                                   image=scene["image"])
        out.loss.backward()
        return out.loss.detach(), inv.grad, normals.grad

    (v1, gd1, gn1), (v5, gd5, gn5), (v0, gd0, gn0) = grads(1.0), grads(5.0), grads(0.0)
    assert v1 == v5 == v0
    assert torch.equal(gd1, gd5) and torch.equal(gd1, gd0)
    assert torch.allclose(gn5, 5.0 * gn1) and gn1.abs().sum() > 0 and not gn0.abs().sum()
    with pytest.raises(ValueError, match="normal_gradient_scale"):
        DepthNormalConsistency(normal_gradient_scale=-1.0)


def test_normal_direction_target_blur_keeps_a_plane_and_removes_roughness(scene):
    from selfsup_geo.losses import NormalDirection
    from selfsup_geo.losses.base import TermOutput
    from selfsup_geo.losses.normal_direction import _normal_direction

    s = scene
    exact = TermOutput(*_normal_direction(s["normals"], s["inv_depth"], s["K"], True, 0)).map
    blurred = TermOutput(*_normal_direction(s["normals"], s["inv_depth"], s["K"], True, 2)).map
    inner = (..., slice(3, -3), slice(3, -3))
    assert exact[inner].max() < 1e-9 and blurred[inner].max() < 1e-9  # a plane: its own normals either way
    g = torch.Generator().manual_seed(0)
    rough = s["inv_depth"] * (1 + 0.02 * torch.randn(s["inv_depth"].shape, generator=g, dtype=s["inv_depth"].dtype))
    rough_exact = TermOutput(*_normal_direction(s["normals"], rough, s["K"], True, 0)).map
    rough_blurred = TermOutput(*_normal_direction(s["normals"], rough, s["K"], True, 2)).map
    assert rough_blurred[inner].mean() < 0.25 * rough_exact[inner].mean()
    with pytest.raises(ValueError, match="target_blur"):
        NormalDirection(target_blur=-1)


def test_normal_direction_half_weight_depth_is_the_inverse_variance_weighted_mean(scene):
    from selfsup_geo.geometry import inv_depth_to_depth, normals_from_depth
    from selfsup_geo.losses import NormalDirection
    from selfsup_geo.losses.normal_direction import depth_trust_weight

    s = scene
    depth = inv_depth_to_depth(s["inv_depth"])
    # The weight by hand: 1 at the camera, 1/2 at D_half, 1/5 at twice it.
    D = torch.tensor([0.0, 10.0, 20.0], dtype=torch.float64).view(1, 1, 1, 3)
    assert torch.allclose(depth_trust_weight(D, 10.0), torch.tensor([1.0, 0.5, 0.2], dtype=torch.float64).view(1, 1, 1, 3))
    # Normals wrong by a known amount: the error of each pixel is 0.5 |N - N_c|^2, weighted by 1 / (1 + (D/D_half)^2).
    g = torch.Generator().manual_seed(1)
    normals = (s["normals"] + 0.3 * torch.randn(s["normals"].shape, generator=g, dtype=s["normals"].dtype)
               ).requires_grad_()
    inv = s["inv_depth"].clone().requires_grad_()
    out = NormalDirection(detach_target=True, half_weight_depth=2.0)(normals=normals, inv_depth=inv, K=s["K"])
    pixel = 0.5 * (normals.detach() - normals_from_depth(depth, s["K"])).pow(2).sum(1, keepdim=True)
    w = 1.0 / (1.0 + (depth / 2.0) ** 2)
    assert torch.allclose(out.loss, (w * pixel).sum() / w.sum(), rtol=1e-12)
    assert not torch.allclose(out.loss, pixel.mean(), rtol=1e-3)  # the plane's depth varies: the weights matter
    out.loss.backward()
    assert inv.grad is None and normals.grad.abs().sum() > 0  # the weight is data, the target detached: no D grad
    plain = NormalDirection(detach_target=True)(normals=normals.detach(), inv_depth=s["inv_depth"], K=s["K"])
    assert torch.allclose(plain.loss, pixel.mean(), rtol=1e-12)
    for bad in (0.0, -5.0, float("inf"), True, "far"):
        with pytest.raises(ValueError, match="half_weight_depth"):
            NormalDirection(half_weight_depth=bad)


def test_half_weight_depth_reaches_the_term_from_a_config():
    from selfsup_geo.losses import CompositeLoss

    loss = CompositeLoss({"normal_direction": {"weight": 1.0, "half_weight_depth": 10}})
    assert loss.terms["normal_direction"].half_weight_depth == 10.0


@pytest.mark.parametrize("term", ["depth_normal", "depth_normal_gt", "inv_depth_smoothness"])
def test_scale_invariant_keeps_the_value_and_removes_the_gradient_that_pushes_surfaces_away(scene, term):
    """Float64: the same value; the plain term's gradient has a component along x -> s x (positive: shrinking the
    inverse depth lowers it), the scale-invariant one has none in either image, and elsewhere it is unchanged."""
    from selfsup_geo.losses.bounds import DepthNormalWithTrueNormals

    noise = torch.rand((2, *scene["inv_depth"].shape[1:]), generator=torch.Generator().manual_seed(0),
                       dtype=torch.float64)
    inv0 = scene["inv_depth"].double().expand(2, -1, -1, -1) * torch.tensor([1.0, 2.0]).view(2, 1, 1, 1).double()
    inv0 = inv0 + 0.02 * noise
    normals = scene["normals"].double().expand(2, -1, -1, -1)
    image, K = scene["image"].double().expand(2, -1, -1, -1), scene["K"].double().expand(2, -1, -1)
    make = {"depth_normal": DepthNormalConsistency, "depth_normal_gt": DepthNormalWithTrueNormals,
            "inv_depth_smoothness": InverseDepthSmoothness}[term]
    inputs = {"depth_normal": {"normals": normals, "K": K}, "depth_normal_gt": {"normals_gt": normals, "K": K},
              "inv_depth_smoothness": {}}[term]

    def value_and_grad(scale_invariant):
        inv = inv0.clone().requires_grad_()
        out = make(scale_invariant=scale_invariant)(inv_depth=inv, image=image, **inputs)
        out.loss.backward()
        return out.loss.detach(), inv.grad

    (plain, g_plain), (free, g_free) = value_and_grad(False), value_and_grad(True)
    assert torch.allclose(plain, free, rtol=1e-12, atol=0)

    def along_scale(g):  # the directional derivative along x -> s x, per image
        return (g * inv0).sum(dim=(1, 2, 3))

    assert (along_scale(g_plain) > 1e-3 * g_plain.abs().sum()).all()
    assert along_scale(g_free).abs().max() < 1e-12 * g_free.abs().sum()
    # the part of the plain gradient orthogonal to the scaling is kept: g_free = g_plain - (<g, x> / <1, x>) per image
    mean = inv0.mean(dim=(1, 2, 3), keepdim=True)
    expected = g_plain - along_scale(g_plain).view(2, 1, 1, 1) / (mean * inv0[0].numel())
    assert torch.allclose(g_free, expected, rtol=1e-9, atol=1e-15)
