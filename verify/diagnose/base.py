"""The diagnosis plug-in interfaces: nominal models, effect augmentations, the result.

Each interchangeable piece is a small class behind one base class here
(pysindy-style): a `NominalModel` (its channels, parameters, extension hooks
and a windowed predictor) and an `Augmentation` (one effect family of
effects.md: name, description, parameters, the hooks it fills). The engine
only composes them; adding a family or a nominal is a new file in
`augmentations/` or `nominal/`. Never: fit, rank or report here.
"""

from __future__ import annotations

import importlib
import pkgutil
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

# The family names exactly as effects.md spells them, in its table order (used
# to break exact ties). CHOICE: copied here because effects.md lives outside the
# repository; tests/test_diagnose_registry.py checks the two agree when it is present.
EFFECT_NAMES: tuple[str, ...] = (
    "membrane_nonlinear_elasticity", "membrane_viscoelasticity", "gas_polytropic", "pneumatic_line",
    "air_leak", "fluid_inertance", "series_resistance", "trapped_air", "orifice_law", "valve_asymmetry",
    "valve_hysteresis", "supply_droop", "sensor_gain_offset", "sensor_lag", "channel_skew",
)
VERDICT_NONE = "none"
VERDICT_UNEXPLAINED = "unexplained"


@dataclass(frozen=True)
class Param:
    """One estimated parameter: its unit is also in its name (`R_mmHg_s_per_mL`)."""

    name: str
    unit: str
    init: float
    lower: float
    upper: float
    description: str = ""
    scale: float = 1.0  # typical magnitude (the optimiser works on value/scale)

    def clipped_init(self) -> float:
        span = self.upper - self.lower
        return float(np.clip(self.init, self.lower + 1e-9 * span, self.upper - 1e-9 * span))


@dataclass
class Prepared:
    """A recording as a nominal model uses it: a uniform grid at the model's rate.

    `inputs` drive the model (measured, used as they are); `outputs` are the
    measured channels it predicts; `regime` holds the variables the residual is
    binned by (pressure, flow, ...); `beat_starts` are sample indices.
    """

    t_s: np.ndarray
    fs_hz: float
    inputs: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray]
    regime: dict[str, np.ndarray]
    beat_starts: np.ndarray
    noise_sd: dict[str, float]
    bandwidth_hz: dict[str, float]
    source: str = "<memory>"
    meta: dict = field(default_factory=dict)
    aux: dict[str, np.ndarray] = field(default_factory=dict)  # model-private precomputed arrays

    @property
    def n(self) -> int:
        return int(self.t_s.size)


@dataclass
class HookContext:
    """What an augmentation may look at while it modifies the nominal's computation."""

    data: Prepared
    dt_s: float
    windows: Sequence[tuple[int, int]]


class NominalModel(ABC):
    """A physics model of one loop, predicting its output channels from its inputs.

    `hooks` names the extension points an augmentation may fill (and documents
    the payload each one passes); `predict` must call every augmentation's
    `apply` for each hook it supports, in a fixed order.
    """

    name: ClassVar[str]
    title: ClassVar[str]
    description: ClassVar[str]
    inputs: ClassVar[tuple[str, ...]]
    outputs: ClassVar[tuple[str, ...]]
    units: ClassVar[Mapping[str, str]]
    hooks: ClassVar[Mapping[str, str]]
    # channels whose gain/offset error is identifiable (not absorbed by the nominal's parameters)
    gain_identifiable_channels: ClassVar[tuple[str, ...]] = ()
    # channels on which a sensor lag is a distinct hypothesis
    lag_channels: ClassVar[tuple[str, ...]] = ()
    skew_channels: ClassVar[tuple[str, ...]] = ()
    shooting_beats: ClassVar[int] = 1
    n_states: ClassVar[int] = 1  # states whose value at each window start the engine may refine
    # calibrated naming threshold (see engine.load_threshold); None: not calibrated
    threshold_file: ClassVar[str | None] = None
    # judge a candidate on the held-out structure no small change of the current fit's parameters
    # could explain (engine.Engine.compare); for a nominal whose calibration error, not its noise,
    # sets what a family buys on recordings without an effect
    profile_heldout: ClassVar[bool] = False

    @abstractmethod
    def prepare(self, recording: Any) -> Prepared:
        """Validate and resample a recording onto the model's grid."""

    @abstractmethod
    def parameters(self, data: Prepared) -> list[Param]:
        """The nominal's estimated parameters, initial values taken from the data."""

    @abstractmethod
    def predict(self, theta: Mapping[str, float], data: Prepared, augmentations: Sequence["Augmentation"],
                windows: Sequence[tuple[int, int]], x0_offset: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Predicted output channels (NaN outside the windows).

        Each window `[i0, i1)` starts from the measured state at `i0` plus
        `x0_offset[w]` (shape: windows x n_states), so integrator drift cannot
        build up (k-step-ahead prediction / multiple shooting); the engine
        refines the offsets by one Gauss-Newton step per window.
        `theta` holds nominal names and `<augmentation key>.<param>` names.
        """

    def side_evidence(self, data: Prepared, windows: Sequence[tuple[int, int]],
                      base: tuple[Mapping[str, float], Sequence["Augmentation"]],
                      cand: tuple[Mapping[str, float], Sequence["Augmentation"]]) -> dict | None:
        """Evidence between two fitted hypotheses (``(theta, augmentations)`` each) from a logged signal the
        fit does not predict, on ``windows``.

        None: no such evidence (the default, or the two predict the signal alike). Else a dict with at least
        ``verdict``: ``"supported"`` (the signal shows the candidate over the base), ``"contradicted"`` (it
        shows the base over the candidate) or ``"undecided"``, and ``what`` (the signal, in words). The
        engine names no contradicted candidate (Engine._side_evidence).
        """
        return None

    def windows(self, data: Prepared, beats: Sequence[int]) -> list[tuple[int, int]]:
        """Shooting windows covering the given beat numbers (`shooting_beats` beats each)."""
        b = data.beat_starts
        beats = list(beats)
        out = []
        for k in range(0, len(beats), self.shooting_beats):
            chunk = beats[k:k + self.shooting_beats]
            out.append((int(b[chunk[0]]), int(b[chunk[-1] + 1])))
        return out


class Augmentation(ABC):
    """One family of effects.md as a physically parametrised change of a nominal model."""

    name: ClassVar[str]          # exactly as effects.md spells it
    description: ClassVar[str]   # one paragraph, printed by the report
    hooks: ClassVar[frozenset[str]]  # the nominal's extension points it needs

    def __init__(self, channel: str | None = None) -> None:
        self.channel = channel

    @property
    def key(self) -> str:
        return f"{self.name}[{self.channel}]" if self.channel else self.name

    @classmethod
    def variants(cls, nominal: NominalModel) -> list["Augmentation"]:
        """The hypotheses this family makes for a nominal (one per channel where relevant)."""
        aug = cls()
        return [aug] if aug.applies_to(nominal) else []

    def applies_to(self, nominal: NominalModel) -> bool:
        return set(self.hooks) <= set(nominal.hooks)

    def why_not(self, nominal: NominalModel) -> str:
        """Why `applies_to` is False for this nominal (printed in the ranking)."""
        missing = sorted(set(self.hooks) - set(nominal.hooks))
        return f"{nominal.name} has no hook {', '.join(missing)}" if missing else ""

    @abstractmethod
    def parameters(self, nominal: NominalModel, data: Prepared) -> list[Param]:
        """Local parameter names (the engine prefixes them with `key + '.'`)."""

    @abstractmethod
    def apply(self, hook: str, payload: Any, p: Mapping[str, float], ctx: HookContext) -> Any:
        """Return the payload of `hook` modified by this effect (payload untouched for other hooks)."""

    # The synthetic benchmark compares these parameters with the planted truth.
    effect_parameters: ClassVar[tuple[str, ...]] = ()

    # A bench measurement, independent of the recording, that shows this family if it is there: what the page
    # offers where the recording cannot tell the family from another (an alias). ``{channel}`` is filled in;
    # ``bench_checks_by_channel`` overrides it for a channel whose check differs. Advice, not run by the kit.
    bench_check: ClassVar[str] = ""
    bench_checks_by_channel: ClassVar[dict[str, str]] = {}

    def bench_check_text(self) -> str:
        """This hypothesis's bench check ("" where its family states none)."""
        text = self.bench_checks_by_channel.get(self.channel or "", self.bench_check)
        return text.format(channel=self.channel or "")


@dataclass
class Diagnosis:
    """What a diagnosis found, JSON-ready (`to_json`), plus arrays for figures."""

    source: str
    nominal: str
    effect: str
    effects: list[str]
    parameters: dict
    located: dict
    fit: dict
    ranking: list[dict]
    threshold: dict
    unexplained: dict | None
    limits: list[dict]  # verify.diagnose.limits: 95 % bounds on the families not named
    aliases: list[dict]
    steps: list[dict]
    timing_s: float
    arrays: dict = field(default_factory=dict, repr=False)

    def to_json(self) -> dict:
        return _clean({
            "source": self.source, "nominal": self.nominal, "effect": self.effect, "effects": self.effects,
            "parameters": self.parameters, "located": self.located, "fit": self.fit, "ranking": self.ranking,
            "threshold": self.threshold, "unexplained": self.unexplained, "limits": self.limits,
            "aliases": self.aliases,
            "forward_search": self.steps, "timing_s": round(self.timing_s, 3),
        })


def _clean(obj: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, non-finite floats to None (strict JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_clean(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def _discover(package: str, attr: str) -> list[type]:
    pkg = importlib.import_module(package)
    found = []
    for m in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if m.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{package}.{m.name}")
        obj = getattr(mod, attr, None)
        if obj is not None:
            found.append(obj)
    return found


def augmentation_classes() -> list[type[Augmentation]]:
    """Every family in `augmentations/` (a module exporting `AUGMENTATION`), in effects.md order."""
    classes = _discover("verify.diagnose.augmentations", "AUGMENTATION")
    for c in classes:
        if c.name not in EFFECT_NAMES:
            raise RuntimeError(f"augmentation {c.__name__} is named {c.name!r}, not a name in effects.md")
    return sorted(classes, key=lambda c: EFFECT_NAMES.index(c.name))


def nominal_classes() -> dict[str, type[NominalModel]]:
    """Every nominal model in `nominal/` (a module exporting `NOMINAL`), by name."""
    return {c.name: c for c in _discover("verify.diagnose.nominal", "NOMINAL")}
