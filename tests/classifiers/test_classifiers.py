"""The four classifiers against scikit-learn, plain-loop references, gradcheck and onnxruntime.

Every test is parametrised over the registry (timm style): a new classifier is tested by registering it.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch
from scipy.optimize import minimize_scalar
from sklearn.datasets import make_classification
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import train_test_split
from sklearn.naive_bayes import GaussianNB
from sklearn.neighbors import KNeighborsClassifier
from sklearn.neural_network import MLPClassifier
from sklearn.preprocessing import StandardScaler
from sklearn.svm import LinearSVC

from litchi_torch.classifiers import (
    CLASSIFIERS,
    BPNet,
    ClassifierBank,
    CosineKNN,
    LinearSVM,
    NaiveBayes,
    create_classifier,
    load_classifier,
)
from litchi_torch.config import ClassifierConfig, load_config
from litchi_torch.errors import BundleError, ConfigError, DataError, InputError
from litchi_torch.sessions import make_session
from litchi_torch.training.export import export_onnx

NAMES = list(CLASSIFIERS)
SEEDS = (0, 1, 2)


def _dataset(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A realistic 2-class 10-d set: 400 samples, standardised on the train split, 25% held out."""
    X, y = make_classification(
        n_samples=400, n_features=10, n_informative=6, n_redundant=2, class_sep=1.0, flip_y=0.03, random_state=seed
    )
    Xtr, Xte, ytr, yte = train_test_split(X, y, test_size=0.25, random_state=seed, stratify=y)
    scaler = StandardScaler().fit(Xtr)
    return scaler.transform(Xtr), scaler.transform(Xte), ytr, yte


DATA = {seed: _dataset(seed) for seed in SEEDS}


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(a, dtype=torch.float32)


_FITTED: dict[tuple[str, int], object] = {}
#: The kNN voting on every cell: these tests compare per-cell values (the default votes on a 2x
#: coarser grid of the map, which has its own test against scikit-learn below).
CELL_CFG = load_config(overrides={"classifiers": {"knn_grid_step": 1}})


def fitted(name: str, seed: int = 0):
    """Our classifier ``name`` fitted on ``DATA[seed]`` (cached; tests must not modify it)."""
    if (name, seed) not in _FITTED:
        Xtr, _, ytr, _ = DATA[seed]
        _FITTED[name, seed] = create_classifier(name, CELL_CFG).fit(_t(Xtr), torch.as_tensor(ytr), seed=seed)
    return _FITTED[name, seed]


def _sklearn(name: str, seed: int):
    cfg = ClassifierConfig()
    Xtr, _, ytr, _ = DATA[seed]
    ref = {
        "bayes": lambda: GaussianNB(),
        "knn": lambda: KNeighborsClassifier(n_neighbors=cfg.knn_k, metric="cosine", algorithm="brute"),
        "svm": lambda: LinearSVC(C=cfg.svm_c, tol=1e-8, max_iter=100000),
        "bp": lambda: MLPClassifier(hidden_layer_sizes=(7,), activation="logistic", max_iter=2000, random_state=seed),
    }[name]()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return ref.fit(Xtr, ytr)


@torch.no_grad()
def _proba(model, X: np.ndarray) -> np.ndarray:
    return model.predict_proba(_t(X)).numpy()


def test_registry_order_and_config() -> None:
    assert NAMES == ["bayes", "knn", "bp", "svm"]
    cfg = load_config(overrides={"classifiers": {"knn_k": 7, "bp_hidden": 5, "svm_c": 0.5, "knn_soft": True}})
    knn = create_classifier("knn", cfg)
    assert (knn.k, knn.soft) == (7, True)
    assert create_classifier("bp", cfg).hidden_layer.out_channels == 5
    assert create_classifier("svm", cfg.classifiers).c == 0.5
    with pytest.raises(ConfigError, match="unknown classifier 'tree'"):
        create_classifier("tree")


@pytest.mark.parametrize("name", ["bayes", "knn", "svm"])
def test_predictions_agree_with_sklearn(name: str) -> None:
    for seed in SEEDS:
        _, Xte, _, _ = DATA[seed]
        ours = _proba(fitted(name, seed), Xte) > 0.5
        agreement = float((ours == _sklearn(name, seed).predict(Xte).astype(bool)).mean())
        assert agreement >= 0.99, f"{name} seed {seed}: {agreement:.3f}"


def test_bp_accuracy_close_to_mlp() -> None:
    ours, ref = [], []
    for seed in SEEDS:
        _, Xte, _, yte = DATA[seed]
        ours.append(float(((_proba(fitted("bp", seed), Xte) > 0.5) == yte).mean()))
        ref.append(float((_sklearn("bp", seed).predict(Xte) == yte).mean()))
    # 100 held-out samples per seed: one sample is a point, so compare the mean over seeds.
    assert np.mean(ours) >= np.mean(ref) - 0.02, (ours, ref)
    assert min(ours) > 0.6


def test_bayes_probabilities_equal_gaussiannb() -> None:
    for seed in SEEDS:
        _, Xte, _, _ = DATA[seed]
        ref = _sklearn("bayes", seed)
        np.testing.assert_allclose(_proba(fitted("bayes", seed), Xte), ref.predict_proba(Xte)[:, 1], atol=1e-5)
        model = fitted("bayes", seed)
        np.testing.assert_allclose(model.mean.numpy(), ref.theta_, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(model.var.numpy(), ref.var_, rtol=1e-5)


def test_knn_fractions_equal_sklearn() -> None:
    for seed in SEEDS:
        _, Xte, _, _ = DATA[seed]
        np.testing.assert_allclose(
            _proba(fitted("knn", seed), Xte), _sklearn("knn", seed).predict_proba(Xte)[:, 1], atol=1e-6
        )


def test_svm_solves_linearsvc_problem() -> None:
    for seed in SEEDS:
        Xtr, Xte, ytr, _ = DATA[seed]
        model, ref = fitted("svm", seed), _sklearn("svm", seed)
        np.testing.assert_allclose(model.weight.detach().numpy(), ref.coef_[0], atol=1e-4)
        np.testing.assert_allclose(model.bias.item(), ref.intercept_[0], atol=1e-4)
        # sigmoid(scale * f) > 0.5 exactly when f > 0 (eq. 7).
        decision = ref.decision_function(Xte)
        assert np.array_equal(_proba(model, Xte) > 0.5, decision > 0)
        assert float(model.scale) > 0
    # The plain hinge loss (non-smooth; L-BFGS still lands on LinearSVC's labels).
    Xtr, Xte, ytr, _ = DATA[0]
    hinge = LinearSVM(loss="hinge").fit(_t(Xtr), torch.as_tensor(ytr))
    ref = LinearSVC(C=1.0, loss="hinge", tol=1e-8, max_iter=100000).fit(Xtr, ytr)
    assert float(((_proba(hinge, Xte) > 0.5) == ref.predict(Xte).astype(bool)).mean()) >= 0.99
    with pytest.raises(ConfigError, match="squared_hinge"):
        LinearSVM(loss="l1")


def test_svm_platt_scale_minimises_the_platt_loss() -> None:
    """The probability's slope, fitted again by scipy on LinearSVC's decision values: the logistic
    loss against Platt's targets ``(N+ + 1) / (N+ + 2)`` and ``1 / (N- + 2)``, with no offset."""
    for seed in SEEDS:
        Xtr, _, ytr, _ = DATA[seed]
        f = _sklearn("svm", seed).decision_function(Xtr)
        n_pos, n_neg = ytr.sum(), len(ytr) - ytr.sum()
        t = np.where(ytr > 0, (n_pos + 1) / (n_pos + 2), 1 / (n_neg + 2))

        def loss(log_a: float) -> float:
            z = np.exp(log_a) * f
            return float(np.sum(np.logaddexp(0.0, z) - t * z))

        best = minimize_scalar(loss, bounds=(-10, 10), method="bounded", options={"xatol": 1e-10})
        assert float(fitted("svm", seed).scale) == pytest.approx(math.exp(best.x), rel=2e-3)


def test_soft_knn_equals_a_softmax_loop() -> None:
    """The soft kNN's probability is ``sum softmax(sim / T) * label`` over the ``k`` most cosine-similar
    training vectors (all of them when ``k`` exceeds the bank), checked sample by sample."""
    Xtr, Xte, ytr, _ = DATA[0]
    unit = lambda a: a / np.linalg.norm(a, axis=-1, keepdims=True)  # noqa: E731
    for k, temperature in ((5, 0.05), (50, 0.2), (10_000, 0.1)):
        model = CosineKNN(Xtr.shape[1], k=k, soft=True, temperature=temperature).fit(_t(Xtr), torch.as_tensor(ytr))
        sims = unit(Xte) @ unit(Xtr).T
        expected = []
        for row in sims:
            top = np.argsort(-row, kind="stable")[: min(k, len(row))]
            w = np.exp((row[top] - row[top].max()) / temperature)
            expected.append(np.dot(w / w.sum(), ytr[top]))
        np.testing.assert_allclose(_proba(model, Xte), expected, atol=1e-5)


def _pixel_reference(name: str, model, fmap: np.ndarray) -> np.ndarray:
    """Per-pixel loops: sklearn for Bayes / kNN, numpy eq. 7 for the SVM, numpy eq. 5 for the BP net."""
    b, d, h, w = fmap.shape
    out = np.zeros((b, 1, h, w))
    ref = _sklearn(name, 0) if name in ("bayes", "knn") else None
    sig = lambda v: 1.0 / (1.0 + np.exp(-v))  # noqa: E731
    for n in range(b):
        for i in range(h):
            for j in range(w):
                vec = fmap[n, :, i, j]
                if ref is not None:
                    out[n, 0, i, j] = ref.predict_proba(vec[None])[0, 1]
                elif name == "svm":
                    f = vec @ model.weight.detach().numpy() + model.bias.item()
                    out[n, 0, i, j] = sig(float(model.scale) * f)
                else:  # bp: the 3x3 neighbourhood with edge replication
                    rows = np.clip(np.arange(i - 1, i + 2), 0, h - 1)
                    cols = np.clip(np.arange(j - 1, j + 2), 0, w - 1)
                    hood = fmap[n][:, rows][:, :, cols]  # (D, 3, 3)
                    w1 = model.hidden_layer.weight.detach().numpy()
                    hidden = sig(np.einsum("kdij,dij->k", w1, hood) + model.hidden_layer.bias.detach().numpy())
                    w2 = model.output_layer.weight.detach().numpy()[0, :, 0, 0]
                    out[n, 0, i, j] = sig(hidden @ w2 + model.output_layer.bias.item())
    return out


@pytest.mark.parametrize("name", NAMES)
def test_map_equals_per_pixel_loop(name: str) -> None:
    fmap = np.random.default_rng(3).normal(size=(2, 10, 4, 5)).astype(np.float32)
    model = fitted(name)
    with torch.no_grad():
        ours = model(torch.from_numpy(fmap)).numpy()
    assert ours.shape == (2, 1, 4, 5)
    assert ours.min() >= 0.0 and ours.max() <= 1.0
    np.testing.assert_allclose(ours, _pixel_reference(name, model, fmap), atol=2e-5)


@pytest.mark.parametrize("name", NAMES)
def test_neighbourhood_samples(name: str) -> None:
    """(N, D, 3, 3) neighbourhoods: the BP net uses all of them, the others the centre cell."""
    Xtr, _, ytr, _ = DATA[0]
    rng = torch.Generator().manual_seed(0)
    hoods = _t(Xtr)[:, :, None, None] + 0.3 * torch.randn(len(Xtr), 10, 3, 3, generator=rng)
    model = create_classifier(name, CELL_CFG).fit(hoods, torch.as_tensor(ytr))
    with torch.no_grad():
        p = model.predict_proba(hoods)
        if name == "bp":
            expect = torch.sigmoid(model.logits(hoods)).flatten()  # no padding needed on a 3x3 sample
            # (N, D) samples are constant neighbourhoods: same fit as the explicit broadcast.
            flat = BPNet().fit(_t(Xtr), torch.as_tensor(ytr))
            broad = BPNet().fit(_t(Xtr)[:, :, None, None].expand(-1, -1, 3, 3), torch.as_tensor(ytr))
            assert torch.equal(flat.hidden_layer.weight, broad.hidden_layer.weight)
        else:
            centre = create_classifier(name, CELL_CFG).fit(hoods[:, :, 1, 1].contiguous(), torch.as_tensor(ytr))
            expect = centre.predict_proba(hoods[:, :, 1, 1])
    torch.testing.assert_close(p, expect, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_fit_is_deterministic(name: str) -> None:
    Xtr, Xte, ytr, _ = DATA[1]
    a = create_classifier(name).fit(_t(Xtr), torch.as_tensor(ytr), seed=5)
    b = create_classifier(name).fit(_t(Xtr), torch.as_tensor(ytr), seed=5)
    assert torch.equal(_proba_t(a, Xte), _proba_t(b, Xte))
    if name == "bp":
        c = create_classifier(name).fit(_t(Xtr), torch.as_tensor(ytr), seed=6)
        assert not torch.equal(a.hidden_layer.weight, c.hidden_layer.weight)


def _proba_t(model, X: np.ndarray) -> torch.Tensor:
    with torch.no_grad():
        return model.predict_proba(_t(X))


@pytest.mark.parametrize("name", NAMES)
def test_save_load_round_trip(name: str, tmp_path) -> None:
    model = fitted(name)
    path = tmp_path / f"{name}.pt"
    model.save(path)
    fmap = torch.randn(2, 10, 6, 7)
    for loaded in (type(model).load(path), load_classifier(path)):
        assert type(loaded) is type(model) and loaded.config_values() == model.config_values()
        with torch.no_grad():
            assert torch.equal(loaded(fmap), model(fmap))
    other = next(cls for n, cls in CLASSIFIERS.items() if n != name)
    with pytest.raises(BundleError, match=f"holds a classifier '{name}'"):
        other.load(path)


def test_bundle_errors(tmp_path) -> None:
    X = torch.randn(30, 12)
    y = torch.arange(30) % 2
    path = tmp_path / "twelve.pt"
    NaiveBayes(n_features=12).fit(X, y).save(path)
    with pytest.raises(BundleError, match="fitted on 12 features but 10 are given"):
        NaiveBayes.load(path)
    assert NaiveBayes.load(path, n_features=None).n_features == 12
    with pytest.raises(BundleError, match="not found"):
        load_classifier(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(BundleError, match="not a litchi_torch model file"):
        load_classifier(tmp_path / "junk.pt")
    torch.save({"format": "other"}, tmp_path / "foreign.pt")
    with pytest.raises(BundleError, match="not a litchi_torch model file"):
        CosineKNN.load(tmp_path / "foreign.pt")
    with pytest.raises(InputError, match="not fitted"):
        NaiveBayes().save(tmp_path / "unfitted.pt")


def test_bad_input() -> None:
    X, y = torch.randn(20, 10), torch.arange(20) % 2
    for name in NAMES:
        model = create_classifier(name)
        with pytest.raises(InputError, match="not fitted"):
            model(torch.randn(1, 10, 3, 3))
        with pytest.raises(DataError, match="only fruit patches given: add non-fruit patches"):
            model.fit(X, torch.ones(20))
        with pytest.raises(DataError, match="only non-fruit patches given: add fruit patches"):
            model.fit(X, torch.zeros(20))
        with pytest.raises(DataError, match="no training patches"):
            model.fit(torch.zeros(0, 10), torch.zeros(0))
        bad = X.clone()
        bad[3, 2] = float("nan")
        with pytest.raises(DataError, match="NaN or inf \\(first at patch 3\\)"):
            model.fit(bad, y)
        with pytest.raises(InputError, match=r"X must have shape \(N, 10\)"):
            model.fit(torch.randn(20, 9), y)
        with pytest.raises(InputError, match=r"y must have shape \(20,\)"):
            model.fit(X, y[:5])
        with pytest.raises(DataError, match="labels must be 0"):
            model.fit(X, y * 2)
        with pytest.raises(InputError, match="floating point"):
            model.fit(X.long(), y)
        model.fit(X, y)
        with pytest.raises(InputError, match=r"features must have shape \(B, 10, H, W\)"):
            model(torch.randn(1, 9, 3, 3))
        with pytest.raises(InputError, match="NaN or inf"):
            model(torch.full((1, 10, 2, 2), float("nan")))


def _gradcheck_target(name: str) -> torch.nn.Module:
    if name == "knn_soft":
        Xtr, _, ytr, _ = DATA[0]
        return CosineKNN(k=5, soft=True, temperature=0.1).fit(_t(Xtr[:60]), torch.as_tensor(ytr[:60])).double()
    Xtr, _, ytr, _ = DATA[0]
    return create_classifier(name, ClassifierConfig(bp_epochs=20)).fit(_t(Xtr), torch.as_tensor(ytr)).double()


@pytest.mark.parametrize("name", ["bayes", "bp", "svm", "knn_soft"])
def test_gradcheck(name: str) -> None:
    model = _gradcheck_target(name)
    x = torch.randn(1, 10, 3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1), requires_grad=True)
    params = dict(model.named_parameters())
    keys = list(params)
    leaves = [p.detach().clone().requires_grad_(True) for p in params.values()]

    def f(inp: torch.Tensor, *ps: torch.Tensor) -> torch.Tensor:
        return torch.func.functional_call(model, dict(zip(keys, ps)), (inp,))

    assert torch.autograd.gradcheck(f, (x, *leaves), eps=1e-6, atol=1e-5)
    assert (name in ("bp", "svm")) == bool(keys), keys  # only BP and SVM carry trainable parameters


def _export_parity(model: torch.nn.Module) -> None:
    """Export with dynamic h and w (the project's dynamo / opset 18 helper); onnxruntime within 1e-4."""
    g = torch.Generator().manual_seed(0)
    maps = {hw: torch.randn(2, 10, *hw, generator=g) for hw in ((6, 8), (5, 7), (9, 4))}
    session = make_session(export_onnx(model, maps[6, 8], input_name="features", min_size=2))
    for hw in ((5, 7), (9, 4)):
        with torch.no_grad():
            expect = model(maps[hw]).numpy()
        got = session.run(None, {"features": maps[hw].numpy()})[0]
        assert got.shape == expect.shape
        np.testing.assert_allclose(got, expect, atol=1e-4)


@pytest.mark.parametrize("name", NAMES + ["knn_soft"])
def test_onnx_parity(name: str) -> None:
    if name == "knn_soft":
        model = _gradcheck_target("knn_soft").float()
    else:
        model = fitted(name)
    _export_parity(model)


def test_knn_on_a_coarser_grid_is_sklearn_on_pooled_cells_interpolated() -> None:
    """grid_step 2: scikit-learn's kNN on the means of 2x2 cells, then bilinear interpolation."""
    Xtr, Xte, ytr, _ = DATA[0]
    model = CosineKNN(grid_step=2).fit(_t(Xtr), torch.as_tensor(ytr))
    grid = _t(Xte[:48]).T.reshape(1, -1, 6, 8)
    with torch.no_grad():
        got = model(grid)
    pooled = torch.nn.functional.avg_pool2d(grid, 2).reshape(grid.shape[1], -1).T.numpy()
    ref = _sklearn("knn", 0).predict_proba(pooled)[:, 1].reshape(1, 1, 3, 4)
    expect = torch.nn.functional.interpolate(_t(ref), size=(6, 8), mode="bilinear", align_corners=False)
    torch.testing.assert_close(got, expect, atol=1e-6, rtol=0)
    assert load_config(overrides={"classifiers": {"knn_grid_step": 2}}).classifiers.knn_grid_step == 2
    assert create_classifier("knn", load_config(overrides={"classifiers": {"knn_grid_step": 2}})).grid_step == 2
    _export_parity(model)  # odd and even map sizes


def _spherical_kmeans_loop(x: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Lloyd's iterations on the sphere, one row and one prototype at a time, from rows ``first``."""
    unit = x / np.linalg.norm(x, axis=1, keepdims=True)
    centres = unit[first].copy()
    while True:
        members = [[] for _ in centres]
        for row in unit:
            members[int(np.argmax([np.dot(row, c) for c in centres]))].append(row)
        moved = np.array([np.sum(m, 0) / np.linalg.norm(np.sum(m, 0)) if m else c for m, c in zip(members, centres)])
        if np.allclose(moved, centres, atol=1e-7):
            return moved
        centres = moved


def test_knn_prototypes_are_spherical_kmeans_per_class_and_vote_like_sklearn_on_them() -> None:
    """``prototypes`` n: each class's vectors become its share of n spherical k-means centres
    (checked against a loop from the same first draw), and the kNN over them is scikit-learn's."""
    Xtr, Xte, ytr, _ = DATA[0]
    # A bank of two fruit to every three others, so that the shares differ.
    keep = np.concatenate([np.flatnonzero(ytr == 1)[:80], np.flatnonzero(ytr == 0)[:120]])
    Xtr, ytr = Xtr[keep], ytr[keep]
    n = 25
    model = CosineKNN(k=5, prototypes=n).fit(_t(Xtr), torch.as_tensor(ytr), seed=3)
    generator = torch.Generator().manual_seed(3)
    for label, share in ((0, 15), (1, 10)):
        # The draw is over the distinct unit rows, in torch.unique's (sorted) order.
        rows = torch.unique(torch.nn.functional.normalize(_t(Xtr[ytr == label]), dim=1), dim=0).numpy()
        first = torch.randperm(len(rows), generator=generator)[:share].numpy()
        got = model.bank[model.bank_labels == label].numpy()
        np.testing.assert_allclose(got, _spherical_kmeans_loop(rows, first), atol=1e-5)
        # The prototypes are nearer (in cosine) to the class's vectors than the first draw was.
        unit = rows / np.linalg.norm(rows, axis=1, keepdims=True)
        assert (unit @ got.T).max(1).sum() >= (unit @ unit[first].T).max(1).sum()
    assert model.bank.shape == (n, Xtr.shape[1])
    torch.testing.assert_close(model.bank.norm(dim=1), torch.ones(n))
    ref = KNeighborsClassifier(n_neighbors=5, metric="cosine", algorithm="brute")
    ref.fit(model.bank.numpy(), model.bank_labels.numpy())
    np.testing.assert_allclose(_proba(model, Xte), ref.predict_proba(Xte)[:, 1], atol=1e-6)
    # A bank no larger than asked for is kept whole; the setting survives a reload.
    whole = CosineKNN(prototypes=1000).fit(_t(Xtr), torch.as_tensor(ytr))
    assert whole.bank.shape[0] == len(Xtr)
    # Each class keeps at least k prototypes (here 5 of each, not 2 and 3), and repeated training
    # vectors give one prototype, not two.
    # vectors give one prototype, not two: with 30 fruit of 100 and shares alone (2 fruit of 5), no
    # cell could be voted fruit by more than 2 of 5.
    rng = np.random.default_rng(0)
    axis = np.eye(10)[0]
    tight = np.concatenate([axis + 0.1 * rng.standard_normal((30, 10)), -axis + 0.1 * rng.standard_normal((70, 10))])
    few = CosineKNN(k=5, prototypes=5).fit(_t(tight), torch.tensor([1] * 30 + [0] * 70))
    assert sorted(few.bank_labels.tolist()) == [0.0] * 5 + [1.0] * 5
    with torch.no_grad():
        assert float(few(_t(axis).reshape(1, 10, 1, 1))) == 1.0
    twice = np.concatenate([Xtr[:3], Xtr[:3], Xtr[:3]])
    dup = CosineKNN(k=1, prototypes=4).fit(_t(twice), torch.tensor([0, 0, 1] * 3))
    assert dup.bank.shape[0] == 3 and len(torch.unique(dup.bank, dim=0)) == 3
    again = CosineKNN.from_payload(model.to_payload())
    assert again.prototypes == n
    torch.testing.assert_close(again.bank, model.bank)
    assert create_classifier("knn", load_config(overrides={"classifiers": {"knn_prototypes": 8}})).prototypes == 8
    _export_parity(model)


def test_knn_k_clamped_to_bank() -> None:
    model = CosineKNN(k=50).fit(torch.randn(8, 10), torch.tensor([0, 1] * 4))
    with torch.no_grad():
        p = model(torch.randn(1, 10, 2, 3))
    # With every neighbour voting, the share of fruit is the bank's: 4 of 8.
    torch.testing.assert_close(p, torch.full_like(p, 0.5))


def test_bank(tmp_path) -> None:
    Xtr, Xte, ytr, _ = DATA[0]
    bank = ClassifierBank(cfg=CELL_CFG).fit(_t(Xtr), torch.as_tensor(ytr))
    assert bank.names == ("bayes", "knn", "bp", "svm")
    fmap = torch.randn(2, 10, 5, 6)
    with torch.no_grad():
        out = bank(fmap)
        assert out.shape == (2, 4, 5, 6)
        for c, name in enumerate(bank.names):
            assert torch.equal(out[:, c : c + 1], fitted(name)(fmap))
        np.testing.assert_allclose(bank.predict_proba(_t(Xte))[:, 0].numpy(), _proba(fitted("bayes"), Xte))
    trainable = {id(p) for p in bank.finetune_parameters()}
    expected = {id(p) for n in ("bp", "svm") for p in bank.members[n].parameters()}
    assert trainable == expected and len(trainable) == 6
    path = tmp_path / "bank.pt"
    bank.save(path)
    loaded = ClassifierBank.load(path)
    with torch.no_grad():
        assert torch.equal(loaded(fmap), bank(fmap))
    with pytest.raises(BundleError, match="holds a bank 'bank', not one of the classifiers"):
        load_classifier(path)
    with pytest.raises(InputError, match="not fitted"):
        ClassifierBank()(fmap)
    _export_parity(bank)


def test_fit_of_300_patches_is_fast() -> None:
    """Not a timing assertion (see DESIGN.md section 6): the default config fits 300 patches at all."""
    rng = torch.Generator().manual_seed(0)
    # Neighbourhoods of a smooth map (as patches are), so the default kNN's 2x2 means keep the class.
    X = torch.randn(300, 10, 1, 1, generator=rng) + 0.2 * torch.randn(300, 10, 3, 3, generator=rng)
    y = (X[:, 0, 1, 1] + 0.5 * X[:, 3, 1, 1] > 0).long()
    bank = ClassifierBank(cfg=load_config()).fit(X, y)
    with torch.no_grad():
        acc = ((bank.predict_proba(X) > 0.5).long() == y[:, None]).float().mean(0)
    assert bool((acc > 0.8).all()), acc
    assert math.isfinite(float(bank.members["svm"].scale))
