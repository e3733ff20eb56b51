"""Competitive (Kohonen) network for the PCA coefficients (thesis section 5.4.3, eq. 5.10-5.11).

Written by hand with numpy: the thesis used MATLAB's ``newc``/``train``, and scikit-learn (which
has no competitive layer anyway) is not in the project's pinned set.  The network is the
thesis' two-layer structure: nine inputs fully connected to a competitive (mapping) layer
whose weight vectors are the columns of W (eq. 5.10); the node nearest to an input in
Euclidean distance wins and outputs 1, the others 0.

Training is the thesis' unsupervised competitive learning: for every presented input only the
winner moves, w_k <- w_k + alpha (x - w_k) (eq. 5.11), with alpha decaying linearly over the
epochs.  The labels are used only afterwards, as the thesis does ("in an order which is
determined after the training process"): each node takes the majority class of the training
inputs it wins, and nodes that win nothing are removed.  Two deliberate departures, both to
avoid dead nodes: the weights start at randomly chosen training inputs of each class instead
of uniform random numbers in [0, 1], and there are ``nodes_per_class`` nodes per class (a class
can form more than one cluster, e.g. once per revolution with and without vanished knives).

``NetworkBank`` keeps one network per knife count, because the coefficients depend on the
vibration frequency relative to the knife count (see pca.py); that is also how the thesis
tabulates them.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["CompetitiveNetwork", "ModelFileError", "NetworkBank", "FORMAT", "FORMAT_VERSION"]

FORMAT = "defect_analysis.competitive"
FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file that cannot be read as this format."""


class CompetitiveNetwork:
    """Competitive layer with majority-labelled nodes: ``fit(X, y)``, ``predict(X)``."""

    def __init__(self, nodes_per_class: int = 3, learning_rate: float = 0.1, epochs: int = 500,
                 seed: int = 0):
        self.nodes_per_class = int(nodes_per_class)
        self.learning_rate = float(learning_rate)
        self.epochs = int(epochs)
        self.seed = int(seed)
        self.weights_: np.ndarray | None = None  # (nodes, inputs): rows are W's columns
        self.node_labels_: list[str] = []

    # -- training -----------------------------------------------------------------------
    def fit(self, X, y) -> "CompetitiveNetwork":
        X = np.asarray(X, float)
        y = np.asarray([str(v) for v in y])
        if X.ndim != 2 or X.shape[0] != y.size or X.shape[0] == 0:
            raise ValueError(f"X: shape {X.shape} with {y.size} labels; expected (n, inputs) with n labels")
        if not np.all(np.isfinite(X)):
            raise ValueError("X: non-finite values; expected finite inputs")
        rng = np.random.default_rng(self.seed)
        init = []
        for label in sorted(set(y.tolist())):
            rows = np.flatnonzero(y == label)
            pick = rng.choice(rows, size=min(self.nodes_per_class, rows.size), replace=False)
            init.append(X[pick])
        w = np.concatenate(init).copy()
        n = X.shape[0]
        for epoch in range(self.epochs):
            alpha = self.learning_rate * (1.0 - epoch / self.epochs)
            for i in rng.permutation(n):
                x = X[i]
                k = int(np.argmin(((w - x) ** 2).sum(axis=1)))  # the winner
                w[k] += alpha * (x - w[k])  # eq. 5.11
        winners = self._winners(w, X)
        labels, keep = [], []
        for k in range(w.shape[0]):
            won = y[winners == k]
            if won.size:
                values, counts = np.unique(won, return_counts=True)
                labels.append(str(values[np.argmax(counts)]))
                keep.append(k)
        self.weights_ = w[keep]
        self.node_labels_ = labels
        return self

    @staticmethod
    def _winners(w: np.ndarray, X: np.ndarray) -> np.ndarray:
        d = ((X[:, None, :] - w[None, :, :]) ** 2).sum(axis=2)
        return np.argmin(d, axis=1)

    # -- use ------------------------------------------------------------------------------
    @property
    def classes_(self) -> list[str]:
        return sorted(set(self.node_labels_))

    def _check(self, X) -> np.ndarray:
        if self.weights_ is None:
            raise ValueError("network: not trained; call fit() or load() first")
        X = np.atleast_2d(np.asarray(X, float))
        if X.shape[1] != self.weights_.shape[1]:
            raise ValueError(f"X: {X.shape[1]} inputs; expected {self.weights_.shape[1]}")
        return X

    def class_distances(self, X) -> tuple[list[str], np.ndarray]:
        """(classes, distances (n, classes)): distance to the nearest node of each class."""
        X = self._check(X)
        d = np.sqrt(((X[:, None, :] - self.weights_[None, :, :]) ** 2).sum(axis=2))
        classes = self.classes_
        labels = np.asarray(self.node_labels_)
        out = np.stack([d[:, labels == c].min(axis=1) for c in classes], axis=1)
        return classes, out

    def predict(self, X, allowed=None) -> np.ndarray:
        """Class of the winning node for each row (only nodes of ``allowed`` classes compete)."""
        classes, d = self.class_distances(X)
        if allowed is not None:
            mask = np.array([c in allowed for c in classes])
            if not mask.any():
                raise ValueError(f"allowed: none of {sorted(allowed)} is among {classes}")
            d = np.where(mask[None, :], d, np.inf)
        return np.asarray(classes)[np.argmin(d, axis=1)]

    # -- persistence ----------------------------------------------------------------------
    def to_dict(self) -> dict:
        if self.weights_ is None:
            raise ValueError("network: not trained; nothing to save")
        return {"nodes_per_class": self.nodes_per_class, "learning_rate": self.learning_rate,
                "epochs": self.epochs, "seed": self.seed,
                "weights": [[round(float(v), 6) for v in row] for row in self.weights_],
                "node_labels": list(self.node_labels_)}

    @classmethod
    def from_dict(cls, data: dict) -> "CompetitiveNetwork":
        try:
            net = cls(data["nodes_per_class"], data["learning_rate"], data["epochs"], data["seed"])
            w = np.asarray(data["weights"], float)
            labels = [str(v) for v in data["node_labels"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"network: {exc!r}; expected the keys written by to_dict()") from None
        if w.ndim != 2 or w.shape[0] != len(labels) or not np.all(np.isfinite(w)):
            raise ModelFileError(f"network: weights {w.shape} for {len(labels)} labels; "
                                 "expected one finite row per labelled node")
        net.weights_, net.node_labels_ = w, labels
        return net

    def save(self, path) -> None:
        _write_json(path, {"format": FORMAT, "version": FORMAT_VERSION, "kind": "network",
                           "network": self.to_dict()})

    @classmethod
    def load(cls, path) -> "CompetitiveNetwork":
        data = _read_json(path, "network")
        return cls.from_dict(data["network"])


class NetworkBank:
    """One ``CompetitiveNetwork`` per knife count, with the training metadata."""

    def __init__(self, networks: dict[int, CompetitiveNetwork] | None = None,
                 metadata: dict | None = None):
        self.networks = dict(networks or {})
        self.metadata = dict(metadata or {})

    @property
    def knife_counts(self) -> list[int]:
        return sorted(self.networks)

    def fit(self, X, y, knives, **network_kwargs) -> "NetworkBank":
        X = np.asarray(X, float)
        y = np.asarray([str(v) for v in y])
        knives = np.asarray(knives, int)
        for n in sorted(set(knives.tolist())):
            rows = knives == n
            self.networks[n] = CompetitiveNetwork(**network_kwargs).fit(X[rows], y[rows])
        return self

    def network(self, knives: int) -> CompetitiveNetwork | None:
        return self.networks.get(int(knives))

    def predict(self, X, knives, allowed=None) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, float))
        knives = np.broadcast_to(np.asarray(knives, int), (X.shape[0],))
        out = np.empty(X.shape[0], dtype=object)
        for n in sorted(set(knives.tolist())):
            rows = knives == n
            net = self.network(n)
            if net is None:
                raise ValueError(f"knives: no network for {n} knives; trained for {self.knife_counts}")
            out[rows] = net.predict(X[rows], allowed)
        return out.astype(str)

    def save(self, path) -> None:
        _write_json(path, {"format": FORMAT, "version": FORMAT_VERSION, "kind": "bank",
                           "metadata": self.metadata,
                           "networks": {str(n): self.networks[n].to_dict()
                                        for n in self.knife_counts}})

    @classmethod
    def load(cls, path) -> "NetworkBank":
        data = _read_json(path, "bank")
        try:
            nets = {int(n): CompetitiveNetwork.from_dict(d) for n, d in data["networks"].items()}
        except (KeyError, AttributeError, ValueError) as exc:
            if isinstance(exc, ModelFileError):
                raise
            raise ModelFileError(f"{path}: {exc!r}; expected 'networks' keyed by knife count") from None
        return cls(nets, data.get("metadata", {}))


def _write_json(path, data: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(data, indent=1, sort_keys=True, allow_nan=False)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text + "\n", encoding="utf-8")
    tmp.replace(path)


def _read_json(path, kind: str) -> dict:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{path}: {exc}; expected a JSON model file") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not a {FORMAT} file")
    if data.get("version") != FORMAT_VERSION:
        raise ModelFileError(f"{path}: version {data.get('version')!r}; expected {FORMAT_VERSION}")
    if data.get("kind") != kind:
        raise ModelFileError(f"{path}: holds a {data.get('kind')!r}; expected a {kind!r}")
    return data
