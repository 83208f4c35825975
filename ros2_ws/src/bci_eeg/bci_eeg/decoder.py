"""The trained ErrP decoder: a classifier (EEGNet, or the classical xDAWN + tangent space +
logistic regression) with the preprocessing and channel list it was trained with, saved
as named tensors and plain values (loaded with weights_only=True, nothing unpickled), and
the offline calibration that makes it (core: no rclpy)."""
import pathlib
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from sklearn.metrics import accuracy_score, balanced_accuracy_score, roc_auc_score
from sklearn.model_selection import StratifiedKFold

from .eegnet import EEGNet, EEGNetConfig, predict_error_probability, train_eegnet
from .preprocessing import (BadChannels, Preprocessing, channel_positions, epochs_from_raw, epochs_to_arrays,
                            filter_raw)


class DecoderMismatch(ValueError):
    """The stream is not what the decoder was trained on."""


XDAWN_FILTERS, XDAWN_ESTIMATOR = 4, "lwf"


def signal_covariance(pre: Preprocessing, interpolated: bool) -> str:
    """How xDAWN estimates the signal covariance it whitens with: as sampled, or shrunk (Ledoit-Wolf)
    where the epochs are average-referenced or hold interpolated channels. Those have less rank
    than channels, the sampled covariance is singular, and xDAWN's first filter would pick a
    direction that holds only rounding: a float32 stream's differs from a float64 recording's,
    and the decoder's P(error) with it."""
    return XDAWN_ESTIMATOR if pre.reference == "average" or interpolated else "scm"


def xdawn_baseline(signal_cov: str = "scm"):
    """The classical ErrP pipeline: xDAWN covariances -> Riemannian tangent space -> logistic regression."""
    from pyriemann.estimation import XdawnCovariances
    from pyriemann.tangentspace import TangentSpace
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    return make_pipeline(XdawnCovariances(nfilter=XDAWN_FILTERS, estimator=XDAWN_ESTIMATOR, xdawn_estimator=signal_cov),
                         TangentSpace(metric="riemann"),
                         LogisticRegression(C=1.0, class_weight="balanced", max_iter=1000))


class XdawnClassifier:
    """The fitted xDAWN pipeline as plain arrays: filters W, prototypes P, tangent-space
    reference C_ref, logistic weights; predicts exactly as the sklearn pipeline does."""

    ARRAYS = ("filters", "prototypes", "reference", "coef", "intercept")

    def __init__(self, arrays: dict):
        if missing := [k for k in self.ARRAYS if k not in arrays]:
            raise ValueError(f"xDAWN arrays {missing} missing")
        self.arrays = {k: torch.as_tensor(arrays[k], dtype=torch.float64) for k in self.ARRAYS}

    @classmethod
    def fit(cls, X: np.ndarray, y: np.ndarray, signal_cov: str = "scm") -> "XdawnClassifier":
        xcov, ts, lr = xdawn_baseline(signal_cov).fit(X.astype(np.float64), y).named_steps.values()
        return cls({"filters": xcov.Xd_.filters_, "prototypes": xcov.P_, "reference": ts.reference_,
                    "coef": lr.coef_[0], "intercept": lr.intercept_})

    def p_error(self, X: np.ndarray) -> np.ndarray:
        from pyriemann.geometry.covariance import covariances_EP
        from pyriemann.geometry.tangentspace import tangent_space
        a = {k: v.numpy() for k, v in self.arrays.items()}
        covs = covariances_EP(a["filters"] @ X.astype(np.float64), a["prototypes"], estimator=XDAWN_ESTIMATOR)
        z = tangent_space(covs, a["reference"], metric="riemann") @ a["coef"] + a["intercept"][0]
        return 1.0 / (1.0 + np.exp(-z))

    def state_dict(self) -> dict:
        return self.arrays


@dataclass
class ErrPDecoder:
    model: object                # EEGNet or XdawnClassifier
    ch_names: list
    sfreq: float
    pre: Preprocessing = field(default_factory=Preprocessing)
    net: EEGNetConfig = field(default_factory=EEGNetConfig)
    metrics: dict = field(default_factory=dict)
    ch_pos: np.ndarray | None = None  # (channels, 3) m, head frame, from the calibration's montage: what
                                      # interpolates a bad channel online (None: no montage, no interpolation)

    def stream_picks(self, ch_names, sfreq: float) -> np.ndarray:
        """The rows of a stream with these channels that hold the model's, in the model's order:
        channels go by name, as MNE picks them, so the stream may order them otherwise and carry
        others (a model trained on a subset of the cap). One it lacks, or names twice, or
        another sampling rate, raises DecoderMismatch naming it."""
        names = list(ch_names)
        missing = [c for c in self.ch_names if c not in names]
        twice = [c for c in self.ch_names if names.count(c) > 1]
        if missing or twice:
            raise DecoderMismatch(f"stream has {len(names)} channels {names[:4]}..., the model was trained on "
                                  f"{len(self.ch_names)} {self.ch_names[:4]}... (missing: {missing[:8]}; "
                                  f"named twice: {twice[:8]})")
        if abs(float(sfreq) - self.sfreq) > 1e-3:
            raise DecoderMismatch(f"stream at {sfreq:g} Hz, the model was trained at {self.sfreq:g} Hz")
        return np.array([names.index(c) for c in self.ch_names])

    @property
    def kind(self) -> str:
        return "eegnet" if isinstance(self.model, EEGNet) else "xdawn"

    def p_error(self, epochs: np.ndarray) -> np.ndarray:
        """P(ErrP) for (n, channels, times) preprocessed epochs."""
        if isinstance(self.model, EEGNet):
            return predict_error_probability(self.model, epochs)
        return self.model.p_error(epochs)

    def save(self, path) -> pathlib.Path:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".part")
        try:  # a failed save (a full disk) leaves nothing, and never a partial model under the real name
            torch.save({"format": "bci_eeg.ErrPDecoder/1", "kind": self.kind, "state_dict": self.model.state_dict(),
                        "ch_names": list(self.ch_names), "sfreq": float(self.sfreq),
                        "preprocessing": self.pre.to_dict(), "eegnet": self.net.to_dict(), "metrics": self.metrics,
                        "ch_pos": None if self.ch_pos is None else self.ch_pos.tolist()},
                       tmp)
            tmp.replace(path)
        except (OSError, RuntimeError) as err:  # torch's writer reports a full disk as a RuntimeError
            tmp.unlink(missing_ok=True)
            raise OSError(f"could not write {path}: {str(err).splitlines()[0]}") from err
        return path

    @classmethod
    def load(cls, path) -> "ErrPDecoder":
        path = pathlib.Path(path)
        try:
            blob = torch.load(path, weights_only=True)
        except Exception as err:
            # torch's own text advises weights_only=False, which would run whatever the file holds
            raise ValueError(f"{path}: not a decoder checkpoint (torch.load with weights_only=True refused it: "
                             f"{type(err).__name__}); scripts/train_eeg.py writes one") from None
        if not isinstance(blob, dict) or blob.get("format") != "bci_eeg.ErrPDecoder/1":
            raise ValueError(f"{path}: not a bci_eeg ErrP decoder")
        try:
            pre, net = Preprocessing(**blob["preprocessing"]), EEGNetConfig(**blob["eegnet"])
            if blob["kind"] == "xdawn":
                model = XdawnClassifier(blob["state_dict"])
                if model.arrays["filters"].shape[1] != len(blob["ch_names"]):
                    raise ValueError(f"xDAWN filters for {model.arrays['filters'].shape[1]} channels, "
                                     f"{len(blob['ch_names'])} channel names")
            else:
                model = EEGNet(len(blob["ch_names"]), pre.n_times(blob["sfreq"]), net)
                model.load_state_dict(blob["state_dict"])
                model.eval()
        except KeyError as err:
            raise ValueError(f"{path}: a decoder checkpoint without {err}; "
                             "retrain it with scripts/train_eeg.py") from None
        except (TypeError, ValueError, RuntimeError) as err:  # torch tells a wrong layout in a RuntimeError
            lines = [line.strip() for line in str(err).splitlines() if line.strip()] or [type(err).__name__]
            raise ValueError(f"{path}: weights of another layout than the decoder it describes "
                             f"({lines[min(1, len(lines) - 1)]}); retrain it with scripts/train_eeg.py") from None
        ch_pos = blob.get("ch_pos")
        if ch_pos is not None:
            ch_pos = np.asarray(ch_pos, np.float64)
            if ch_pos.shape != (len(blob["ch_names"]), 3):
                raise ValueError(f"{path}: channel positions of shape {ch_pos.shape} for "
                                 f"{len(blob['ch_names'])} channel names")
        return cls(model, blob["ch_names"], blob["sfreq"], pre, net, blob["metrics"], ch_pos)


def _mismatch(first, raw, index: int) -> str:
    """How recording `index` differs from the first, each named by its file where it has one."""
    a, b = (next((pathlib.Path(f).name for f in r.filenames if f), f"recording {i + 1}")
            for r, i in ((first, 0), (raw, index)))
    if first.info["sfreq"] != raw.info["sfreq"] or len(first.ch_names) != len(raw.ch_names):
        return (f"{a} has {len(first.ch_names)} channels at {first.info['sfreq']:g} Hz, {b} "
                f"{len(raw.ch_names)} at {raw.info['sfreq']:g} Hz")
    other = [n for n in raw.ch_names if n not in first.ch_names]
    return f"{b} has {', '.join(other[:3])}, which {a} has not" if other else f"{b} has {a}'s channels in another order"


def epochs_from_recordings(raws, pre: Preprocessing = Preprocessing(), report: dict | None = None) -> tuple:
    """Every recording filtered and epoched the offline way -> (X, y, ch_names, sfreq). As online,
    an epoch's flat or saturated channels are interpolated (and a file's info["bads"] in all its
    epochs), and an epoch with too many left out; `report` gets how many of each, by channel."""
    xs, ys = [], []
    ch_names, sfreq = raws[0].ch_names, raws[0].info["sfreq"]
    for i, raw in enumerate(raws):  # all of them before the first is filtered
        if raw.ch_names != ch_names or raw.info["sfreq"] != sfreq:
            raise DecoderMismatch(f"recordings differ in channels or sampling rate: {_mismatch(raws[0], raw, i)}; "
                                  "calibrate on one setup")
    for raw in raws:
        bad = BadChannels(ch_names, channel_positions(raw.info), marked=raw.info["bads"])
        X, y = epochs_to_arrays(epochs_from_raw(filter_raw(raw, pre), pre), pre, bad)
        xs.append(X), ys.append(y)
        if report is not None:
            report["refused_epochs"] = report.get("refused_epochs", 0) + bad.refused
            channels = report.setdefault("interpolated", {})
            for names, n in bad.interpolated.items():
                for name in names:
                    channels[name] = channels.get(name, 0) + n
    return np.concatenate(xs), np.concatenate(ys), list(ch_names), float(sfreq)


def scores(y: np.ndarray, p_error: np.ndarray) -> dict:
    pred = (p_error >= 0.5).astype(int)
    return {"accuracy": float(accuracy_score(y, pred)), "balanced_accuracy": float(balanced_accuracy_score(y, pred)),
            "roc_auc": float(roc_auc_score(y, p_error)) if len(set(y)) == 2 else float("nan")}


# each decoder's classifier (--classifier) -> the name of its cross-validation scores
CV_NAMES = {"eegnet": "eegnet", "xdawn": "xdawn_ts_lr"}
CLASSIFIERS = tuple(CV_NAMES)


def cross_validate(X: np.ndarray, y: np.ndarray, net: EEGNetConfig = EEGNetConfig(), folds: int = 5,
                   seed: int = 0, signal_cov: str = "scm") -> dict:
    """Out-of-fold scores of EEGNet and of the xDAWN baseline on the same stratified splits."""
    eegnet, xdawn = CV_NAMES["eegnet"], CV_NAMES["xdawn"]
    p = {eegnet: np.zeros(len(y)), xdawn: np.zeros(len(y))}
    seconds = {name: 0.0 for name in p}
    for fold, (train, test) in enumerate(StratifiedKFold(folds, shuffle=True, random_state=seed).split(X, y)):
        t = time.perf_counter()
        p[eegnet][test] = predict_error_probability(train_eegnet(X[train], y[train], net, seed + fold), X[test])
        seconds[eegnet] += time.perf_counter() - t
        t = time.perf_counter()
        p[xdawn][test] = XdawnClassifier.fit(X[train], y[train], signal_cov).p_error(X[test])
        seconds[xdawn] += time.perf_counter() - t
    return {name: {**scores(y, p[name]), "train_s_per_fold": seconds[name] / folds} for name in p}


def better_classifier(cv: dict) -> str:
    """The classifier whose out-of-fold balanced accuracy is higher (EEGNet on a tie)."""
    return max(CLASSIFIERS, key=lambda kind: (cv[CV_NAMES[kind]]["balanced_accuracy"], kind == "eegnet"))


def check_calibration(kind: str, net: EEGNetConfig, folds: int) -> None:
    """What calibrate() refuses before it reads an epoch: an unknown classifier, an EEGNet trained
    for no epoch, a cross-validation of one fold."""
    if kind not in CLASSIFIERS:
        raise ValueError(f"classifier {kind!r}: one of {', '.join(CLASSIFIERS)}")
    if kind == "eegnet" and net.epochs < 1:
        raise ValueError(f"epochs {net.epochs}: an EEGNet trains for 1 or more")
    if folds < 0 or folds == 1:
        raise ValueError(f"folds {folds}: 0 (no cross-validation) or 2 and more")


def calibrate(raws, kind: str = "eegnet", net: EEGNetConfig = EEGNetConfig(), folds: int = 5, seed: int = 0,
              pre: Preprocessing = Preprocessing()) -> ErrPDecoder:
    """Algorithm 1, first step: theta_EEG* from the offline epochs; metrics from cross-validation."""
    check_calibration(kind, net, folds)
    bad_channels = {}
    X, y, ch_names, sfreq = epochs_from_recordings(raws, pre, bad_channels)
    if min(np.sum(y == 0), np.sum(y == 1)) < max(folds, 2):
        raise ValueError(f"{int(np.sum(y == 0))} correct and {int(np.sum(y == 1))} error epochs (and "
                         f"{bad_channels['refused_epochs']} left out, with too many channels off): "
                         + (f"{folds}-fold cross-validation needs at least {folds}" if folds > 2 else
                            "a decoder needs at least 2") + " of each")
    metrics = {"epochs": int(len(y)), "errors": int(y.sum()), "classifier": kind, "bad_channels": bad_channels}
    signal_cov = signal_covariance(pre, bool(bad_channels.get("interpolated")))
    if folds > 1:
        metrics["cv"] = cross_validate(X, y, net, folds, seed, signal_cov)
    t = time.perf_counter()
    model = train_eegnet(X, y, net, seed) if kind == "eegnet" else XdawnClassifier.fit(X, y, signal_cov)
    metrics["train_s"] = time.perf_counter() - t
    return ErrPDecoder(model, ch_names, sfreq, pre, net, metrics, channel_positions(raws[0].info))
