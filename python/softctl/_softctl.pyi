"""Type stubs of the extension module ``softctl._softctl`` (python/src/lib.rs)."""

from os import PathLike
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Point = Union[npt.NDArray[np.float64], Sequence[float]]

class SoftctlError(Exception):
    """An error of softctl: the same one-line message the ``softctl`` command prints."""

class Model:
    """A learned model (the model file of docs/model-file.md)."""

    def __new__(cls, text: str) -> "Model": ...
    def to_json(self) -> str:
        """The model file's text, byte for byte what ``softctl identify`` writes."""
    @property
    def dt(self) -> float: ...
    @property
    def p_max(self) -> float: ...
    @property
    def chambers(self) -> int: ...
    @property
    def history(self) -> int: ...
    @property
    def rho_a(self) -> float: ...
    @property
    def rest(self) -> npt.NDArray[np.float64]: ...
    @property
    def gains(self) -> Optional[Tuple[float, float]]: ...
    def _stability(
        self,
        kp: Optional[float] = None,
        ki: Optional[float] = None,
        feedback_map: str = "jacobian",
        at: Optional[Sequence[float]] = None,
        band: float = 0.02,
    ) -> str: ...
    def _tune(
        self,
        trajectories: str = "helix:100,lemniscate:100",
        structure: str = "diagonal",
        margin: float = 0.98,
        gain_margin: float = 1.3,
    ) -> str: ...
    def _predict(self, paths: Sequence[Union[str, PathLike[str]]]) -> str: ...

class Controller:
    """The paper's controller, one control period per :meth:`step`.

    Build it with :meth:`from_model`.
    """

    @staticmethod
    def from_model(
        model: Model,
        *,
        kp: Optional[float] = None,
        ki: Optional[float] = None,
        mode: str = "ff+fb",
        feedback_map: str = "jacobian",
        inversion: str = "realtime",
        anti_windup: bool = True,
        p_max: Optional[float] = None,
    ) -> "Controller":
        """The controller of ``model``.

        Parameters
        ----------
        model : Model
        kp, ki : float, optional
            K_P = kp·I and K_I = ki·I (1/s); both or neither (default: the model's).
        mode : {"ff+fb", "ff", "fb"}
        feedback_map : {"jacobian", "paper"}
        inversion : {"realtime", "offline"}
            The feedforward inversion: ``realtime`` (warm-started Gauss-Newton, a few µs
            a period) or ``offline`` (the multi-start solve :func:`softctl.track` uses by
            default, tens of µs).
        anti_windup : bool
            Conditional integration on saturation (False: the paper's plain PI).
        p_max : float, optional
            A lower pressure limit than the model's, kPa.

        Returns
        -------
        Controller

        Raises
        ------
        ValueError
            For an unknown mode, map or inversion, or one gain without the other.
        SoftctlError
            When the controller cannot be built (no gains, non-finite gains).
        """
    def step(self, reference: _Point, measurement: Optional[_Point]) -> npt.NDArray[np.float64]:
        """One control period.

        Parameters
        ----------
        reference : array_like, shape (3,)
            The desired tip, mm.
        measurement : array_like, shape (3,), or None
            The measured tip, mm; ``None`` when it was not measured.

        Returns
        -------
        numpy.ndarray, shape (n,)
            The saturated pressure command, kPa.

        Raises
        ------
        ValueError
            For a wrong shape or a non-finite entry.
        TypeError
            For something that is not 3 numbers.
        """
    def reset(self) -> None:
        """Clears the integral, the warm start and the last command."""
    @property
    def dt(self) -> float: ...
    @property
    def p_max(self) -> float: ...
    @property
    def gains(self) -> Tuple[float, float]: ...
    @property
    def integral(self) -> npt.NDArray[np.float64]: ...
    @property
    def p_ff(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def p_fb(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def saturated(self) -> bool: ...

class SimPlant:
    """The built-in simulator behind the Python plant interface."""

    def __init__(self, unit: int = 0, seed: int = 0, chambers: Optional[int] = None) -> None: ...
    def hello(self) -> dict: ...
    def step(self, pressures: Sequence[float]) -> dict: ...
    def ground_truth(self) -> Optional[npt.NDArray[np.float64]]: ...

def identify(
    paths: Sequence[str],
    out: str,
    *,
    degree: int = 2,
    history: Optional[int] = None,
    lambda_static: float = 1e-4,
    lambda_edmd: float = 1e-4,
    holdout: float = 0.2,
    folds: int = 5,
    structure: str = "paper",
    p_max: Optional[float] = None,
    name: Optional[str] = None,
) -> Tuple[str, list]: ...
def collect(
    out: str,
    *,
    plant: Any = None,
    unit: int = 0,
    chambers: Optional[int] = None,
    seed: int = 0,
    seconds: float = 500.0,
    hold: float = 3.0,
    excitation: str = "staircase",
    p_max: Optional[float] = None,
    rate_limit: Optional[float] = None,
    outputs: int = 3,
) -> str: ...
def track(
    model: Model,
    plant: Any,
    trajectory: str,
    out: str,
    *,
    speed: float = 10.0,
    seed: int = 0,
    unit: int = 0,
    chambers: Optional[int] = None,
    controller: str = "pi",
    mode: str = "ff+fb",
    kp: Optional[float] = None,
    ki: Optional[float] = None,
    feedback_map: str = "jacobian",
    inversion: str = "offline",
    plain_pi: bool = False,
    duration: Optional[float] = None,
    realtime: bool = False,
    no_guard: bool = False,
    allow_unstable: bool = False,
    rate_limit: Optional[float] = None,
    raise_on_trip: bool = True,
) -> Tuple[str, list]: ...
