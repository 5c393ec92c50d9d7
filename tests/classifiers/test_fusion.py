"""Fusion of the four probability maps: OR / vote against a counting loop, the learned fusion on known
masks, persistence, gradcheck, onnxruntime parity, and gradients from the fused map to the classifiers."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from litchi_torch.classifiers import ClassifierBank, LearnedFusion, OrFusion, VoteFusion, make_fusion
from litchi_torch.classifiers.fusion import vote_fusion
from litchi_torch.config import ClassifierConfig, load_config
from litchi_torch.errors import BundleError, ConfigError, DataError, InputError
from litchi_torch.sessions import make_session
from litchi_torch.training.export import export_onnx


def _probs(seed: int, shape=(2, 4, 6, 7)) -> torch.Tensor:
    return torch.rand(shape, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("vote_min", [1, 2, 3, 4])
def test_vote_equals_counting_loop(vote_min: int) -> None:
    probs = _probs(vote_min)
    fused = VoteFusion(vote_min)(probs)
    assert fused.shape == (2, 1, 6, 7)
    p = probs.numpy()
    for threshold in (0.2, 0.5, 0.8):
        for n, i, j in itertools.product(range(2), range(6), range(7)):
            votes = sum(p[n, c, i, j] > threshold for c in range(4))
            assert (votes >= vote_min) == bool(fused[n, 0, i, j] > threshold)
    # The order statistic itself, against numpy's sort.
    np.testing.assert_array_equal(fused[:, 0].numpy(), -np.sort(-p, axis=1)[:, vote_min - 1])


def test_or_is_max_and_factory() -> None:
    probs = _probs(7)
    assert torch.equal(OrFusion()(probs), probs.amax(1, keepdim=True))
    cfg = load_config()
    assert isinstance(make_fusion(cfg), OrFusion)  # paper.yaml: fusion: or
    vote = make_fusion(dataclasses.replace(cfg.classifiers, fusion="vote", vote_min=3))
    assert type(vote) is VoteFusion and vote.vote_min == 3
    learned = make_fusion(ClassifierConfig(fusion="learned", fusion_hidden=6))
    assert isinstance(learned, LearnedFusion) and learned.hidden == 6 and not learned.fitted
    with pytest.raises(ConfigError, match="vote_min"):
        VoteFusion(5)
    with pytest.raises(InputError, match=r"probability maps must have shape \(B, 4, H, W\)"):
        OrFusion()(torch.rand(1, 3, 4, 4))
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        VoteFusion(2)(torch.full((1, 4, 2, 2), 1.5))


def _scene(seed: int, n: int = 6, size: int = 20) -> tuple[torch.Tensor, torch.Tensor]:
    """Known masks (discs) and four maps of it: a blurred one, a high-recall one (extra blobs), a noisy
    one and an uninformative one."""
    g = torch.Generator().manual_seed(seed)
    yy, xx = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    masks = torch.zeros(n, 1, size, size)
    extra = torch.zeros(n, 1, size, size)
    for k in range(n):
        for target in (masks, extra):
            cx, cy = torch.randint(3, size - 3, (2,), generator=g).tolist()
            target[k, 0] = torch.maximum(target[k, 0], (((xx - cx) ** 2 + (yy - cy) ** 2) < 16).float())
    blur = F.avg_pool2d(F.pad(masks, (1, 1, 1, 1), mode="replicate"), 3, 1)
    noise = lambda s: s * torch.randn(masks.shape, generator=g)  # noqa: E731
    maps = torch.cat(
        [
            torch.sigmoid(6 * (blur - 0.5) + noise(1.0)),
            torch.sigmoid(6 * (torch.maximum(masks, extra) - 0.5) + noise(0.5)),
            torch.sigmoid(4 * (masks - 0.5) + noise(2.5)),
            torch.rand(masks.shape, generator=g),
        ],
        dim=1,
    )
    return maps, masks


def _bce(p: torch.Tensor, masks: torch.Tensor) -> float:
    return float(F.binary_cross_entropy(p.clamp(1e-6, 1 - 1e-6), masks))


def test_learned_fusion_beats_or_vote_and_each_map() -> None:
    maps, masks = _scene(0)
    fusion = LearnedFusion().fit(maps, masks, seed=0)
    test_maps, test_masks = _scene(1)
    with torch.no_grad():
        learned = fusion(test_maps)
    assert learned.shape == test_masks.shape
    others = [test_maps[:, c : c + 1] for c in range(4)] + [OrFusion()(test_maps), VoteFusion(2)(test_maps)]
    assert _bce(learned, test_masks) < min(_bce(p, test_masks) for p in others)
    acc = lambda p: float(((p > 0.5).float() == test_masks).float().mean())  # noqa: E731
    assert acc(learned) >= max(acc(p) for p in others)
    # Seeded: refitting gives the same module; another seed another one.
    again = LearnedFusion().fit(maps, masks, seed=0)
    assert all(torch.equal(a, b) for a, b in zip(fusion.state_dict().values(), again.state_dict().values()))
    other = LearnedFusion().fit(maps, masks, seed=1)
    assert not torch.equal(other.mix.weight, fusion.mix.weight)


def test_learned_fusion_equals_a_numpy_loop() -> None:
    """The fused probability, cell by cell from the module's weights: the maps' logits (clamped
    to [1e-6, 1 - 1e-6]), a 1x1 mix, a sigmoid, a 3x3 convolution over the edge-replicated
    hidden maps, a sigmoid."""
    maps, masks = _scene(0)
    fusion = LearnedFusion().fit(maps, masks, seed=0)
    probs = _probs(3).double().numpy()
    with torch.no_grad():
        got = fusion(torch.from_numpy(probs).float()).double().numpy()
    w1, b1 = fusion.mix.weight.detach().double().numpy()[:, :, 0, 0], fusion.mix.bias.detach().double().numpy()
    w2, b2 = fusion.spatial.weight.detach().double().numpy()[0], fusion.spatial.bias.item()
    sig = lambda v: 1 / (1 + np.exp(-v))  # noqa: E731
    p = np.clip(probs, 1e-6, 1 - 1e-6)
    hidden = sig(np.einsum("kc,bcij->bkij", w1, np.log(p / (1 - p))) + b1[None, :, None, None])
    b, _, h, w = probs.shape
    want = np.zeros((b, 1, h, w))
    for n, i, j in itertools.product(range(b), range(h), range(w)):
        rows, cols = np.clip(np.arange(i - 1, i + 2), 0, h - 1), np.clip(np.arange(j - 1, j + 2), 0, w - 1)
        want[n, 0, i, j] = sig(np.sum(w2 * hidden[n][:, rows][:, :, cols]) + b2)
    np.testing.assert_allclose(got, want, atol=2e-5)


def test_learned_fusion_round_trip_and_errors(tmp_path) -> None:
    maps, masks = _scene(2, n=2, size=10)
    fusion = LearnedFusion(epochs=20).fit(maps, masks)
    path = tmp_path / "fusion.pt"
    fusion.save(path)
    loaded = LearnedFusion.load(path, n_features=4)
    assert loaded.config_values() == {"hidden": 4, "epochs": 20, "lr": 0.05}
    with torch.no_grad():
        assert torch.equal(loaded(maps), fusion(maps))
    with pytest.raises(BundleError, match="fitted on 4 features but 10 are given"):
        LearnedFusion.load(path, n_features=10)
    with pytest.raises(BundleError, match="holds a fusion 'learned', not a bank"):
        ClassifierBank.load(path)
    with pytest.raises(InputError, match="not fitted"):
        LearnedFusion()(maps)
    with pytest.raises(InputError, match="must match the probability maps"):
        LearnedFusion().fit(maps, masks[:, :, :5])
    with pytest.raises(DataError, match="no fruit pixels"):
        LearnedFusion().fit(maps, torch.zeros_like(masks))
    with pytest.raises(DataError, match="all fruit"):
        LearnedFusion().fit(maps, torch.ones_like(masks))
    with pytest.raises(InputError, match=r"masks must have shape \(B, 1, H, W\)"):
        LearnedFusion().fit(maps, masks.expand(-1, 2, -1, -1))


def test_gradcheck_fusions() -> None:
    maps, masks = _scene(3, n=2, size=8)
    fusion = LearnedFusion(epochs=30).fit(maps, masks).double()
    x = (0.05 + 0.9 * _probs(4, (1, 4, 3, 4))).double().requires_grad_(True)
    keys = [k for k, _ in fusion.named_parameters()]
    leaves = [p.detach().clone().requires_grad_(True) for p in fusion.parameters()]

    def f(inp: torch.Tensor, *ps: torch.Tensor) -> torch.Tensor:
        return torch.func.functional_call(fusion, dict(zip(keys, ps)), (inp,))

    assert torch.autograd.gradcheck(f, (x, *leaves), eps=1e-6, atol=1e-5)
    # The vote's order statistic passes the gradient to the deciding classifier (distinct values).
    assert torch.autograd.gradcheck(lambda p: vote_fusion(p, 2), (x,), eps=1e-6, atol=1e-5)


def _export_parity(model: torch.nn.Module) -> None:
    """Export with dynamic h and w (the project's dynamo / opset 18 helper); onnxruntime within 1e-4."""
    session = make_session(export_onnx(model, _probs(0, (2, 4, 6, 8)), input_name="probs", min_size=2))
    for h, w in ((5, 7), (9, 4)):
        x = _probs(h * w, (2, 4, h, w))
        with torch.no_grad():
            expect = model(x).numpy()
        np.testing.assert_allclose(session.run(None, {"probs": x.numpy()})[0], expect, atol=1e-4)


@pytest.mark.parametrize("kind", ["or", "vote", "learned"])
def test_onnx_parity(kind: str) -> None:
    if kind == "learned":
        maps, masks = _scene(5, n=2, size=10)
        model = LearnedFusion(epochs=30).fit(maps, masks)
    else:
        model = make_fusion(ClassifierConfig(fusion=kind, vote_min=3))
    _export_parity(model)


def test_gradients_flow_from_fused_map_to_classifiers() -> None:
    """The end-to-end fine-tuning building block: features -> bank -> learned fusion -> pixel loss."""
    g = torch.Generator().manual_seed(0)
    X = torch.randn(120, 10, 3, 3, generator=g)
    y = (X[:, 0, 1, 1] - X[:, 4, 1, 1] > 0).long()
    bank = ClassifierBank(cfg=ClassifierConfig(bp_epochs=50, knn_soft=True)).fit(X, y)
    features = torch.randn(2, 10, 12, 12, generator=g)
    masks = (features[:, :1] - features[:, 4:5] > 0).float()
    with torch.no_grad():
        fusion = LearnedFusion(epochs=50).fit(bank(features), masks)
    params = bank.finetune_parameters() + fusion.finetune_parameters()
    assert len(params) == 6 + 4  # BP (2 convs: w, b), SVM (w, b); fusion (2 convs: w, b)
    features.requires_grad_(True)
    loss = F.binary_cross_entropy(fusion(bank(features)), masks)
    grads = torch.autograd.grad(loss, params + [features])
    for p, grad in zip(params + [features], grads):
        assert grad.shape == p.shape and bool(torch.isfinite(grad).all()) and float(grad.abs().sum()) > 0
    # A few steps of Adam on the fused map's loss lower it (what whole-image fine-tuning will do).
    features = features.detach()
    optimiser = torch.optim.Adam(params, lr=0.01)
    start = loss.item()
    for _ in range(20):
        optimiser.zero_grad()
        step_loss = F.binary_cross_entropy(fusion(bank(features)), masks)
        step_loss.backward()
        optimiser.step()
    assert step_loss.item() < start
    # Every gate of the vote passes gradients too.
    with torch.no_grad():
        probs = bank(features)
    probs.requires_grad_(True)
    VoteFusion(2)(probs).sum().backward()
    assert float(probs.grad.abs().sum()) > 0
