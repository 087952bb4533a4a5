"""Your own laws: a network weight law or an obstacle potential written as a
plain numpy function in a file of your own, named in a scenario where a
built-in law is named::

    [control]
    weight = "mylaws.py:smooth"        # a path relative to the scenario file
    potential = "mylaws.py:cauchy"     # or an importable "package.module:name"

    [control.params]                   # your own parameters, by keyword
    gain = 2.0

A weight law is called once per step as ``smooth(dist, *, d, rho, sigma)`` with
``dist`` the (E,) lengths ``|p_i - p_j|`` of the formation's directed edges at
p[k]; it returns the (E,) weights a_ij.  An obstacle potential is called as
``cauchy(dx, dy, *, ko, sigma_o, R, theta, ah)`` on the (robot, obstacle)
pairs where the robot detects the obstacle ((18): the others feel nothing, as
in (26)), ``dx, dy`` the (M,) components of r = p_i - c(p_i); it returns
``(V, dV/dx, dV/dy)``, each (M,), or ``V`` alone (its gradient is then taken by
central differences).  A law receives only the keywords its signature names
(:data:`WEIGHT_CONTEXT`, :data:`POTENTIAL_CONTEXT`, and ``[control.params]``).

Everything a law returns is checked (shape, dtype, finite) and every failure is
a :class:`LawError` of one line naming the file, the function and what was
wrong; the law's own traceback is kept in ``LawError.detail``.

A law file is code that runs with your rights: colswarm imports exactly the
file or module a scenario names, nothing else (the file's folder is not put on
``sys.path``).

    >>> import numpy as np
    >>> def exponential(dist, *, d):
    ...     return np.exp(-np.abs(dist - d))
    >>> law = UserWeight.of(exponential, "example:exponential")
    >>> law.names, law.needs_detection
    (('d',), False)
    >>> law(np.array([1.0, 2.0]), d=1.0, rho=50.0, sigma=0.8,
    ...     detecting=np.zeros(2, dtype=bool)).round(4).tolist()
    [1.0, 0.3679]
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import keyword
import math
import re
import sys
import threading
import traceback
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .potentials import relative_angle

#: what a weight law may ask for by keyword (besides [control.params])
WEIGHT_CONTEXT: dict[str, str] = {
    "d": "the formation's spacing d (a float)",
    "rho": "the sensing range rho, control.rho (a float)",
    "sigma": "the disconnection threshold sigma of (20), control.sigma (a float)",
    "detecting": "(E,) bool: robot i of each directed edge i -> j detects an obstacle "
                 "(ah_i of (18), as (20) uses it)",
    "src": "(E,) int: robot i of each directed edge i -> j",
    "dst": "(E,) int: robot j of each directed edge i -> j",
    "rel": "(E, 2) float: p_i - p_j of each directed edge",
}

#: what an obstacle potential may ask for by keyword (besides [control.params])
POTENTIAL_CONTEXT: dict[str, str] = {
    "ko": "(M,) the obstacle's gain ko",
    "sigma_o": "(M,) the obstacle's width sigma_o",
    "R": "(M,) the obstacle's radius R",
    "theta": "(M,) the angle theta of (23) between the heading e_x and the line of sight to "
             "the obstacle, in [0, pi]",
    "ah": "(M,) the detection ah of (18): 1.0 on every pair the law is called on",
    "dist": "(M,) |r| (for segment and polygon cores the signed distance to the core)",
    "robot": "(M,) int: the robot i of each pair",
    "obstacle": "(M,) int: the obstacle l of each pair (its index in the scenario)",
    "r": "the robots' radius r (a float)",
    "D": "the detection range of (18) in force (a float)",
}

#: the relative step of the central differences: h = STEP * max(1, ``|r|``) for a
#: gradient from V (error O(h^2) ~ 1e-11 relative, rounding ~ 1e-11), and for a
#: Hessian from a gradient
GRADIENT_STEP = 6.0554544523933395e-06  # cbrt(2.2e-16)
#: the step of a Hessian from V alone (second differences): eps^(1/4) * max(1, ``|r|``)
HESSIAN_STEP = 1.2207031250e-04  # (2**-52) ** 0.25

#: a law file is read whole; larger ones are refused
MAX_LAW_FILE = 16 * 2**20

_REFERENCE = re.compile(r"^(?P<target>.+):(?P<name>[A-Za-z_][A-Za-z0-9_]*)$")
_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


class LawError(ValueError):
    """A user law that cannot be used: one line naming the file, the function
    and what was wrong (``detail``: the law's own traceback, where it raised)."""

    def __init__(self, message: str, detail: str = "") -> None:
        line = " ".join(str(message).split())
        super().__init__(line[:600] + (" ..." if len(line) > 600 else ""))
        self.detail = detail

    def at_step(self, k: int) -> LawError:
        """The same error, saying the step it happened at."""
        err = LawError(f"{self} (at step {k})", self.detail)
        return err


# ----------------------------------------------------------------- references
def is_reference(text: object) -> bool:
    """Whether ``text`` names a user law ("file.py:name", "package.module:name")
    rather than a built-in one."""
    return isinstance(text, str) and ":" in text


@dataclass(frozen=True)
class Reference:
    """A parsed "file.py:name" or "package.module:name"."""

    text: str
    name: str
    path: Path | None  # the file (absolute), or None for a module
    module: str | None

    @property
    def where(self) -> str:
        return str(self.path) if self.path is not None else str(self.module)


def parse_reference(text: str, base: Path | None = None) -> Reference:
    """The reference ``text``; a relative file path is taken from ``base``
    (the scenario file's folder; default the current folder).  LawError if it
    is neither form."""
    m = _REFERENCE.match(text) if isinstance(text, str) else None
    if m is None:
        raise LawError(f"{text!r}: a user law is named 'file.py:function' or "
                       "'package.module:function'")
    target, name = m.group("target"), m.group("name")
    if target.endswith(".py"):
        path = Path(target).expanduser()
        if not path.is_absolute():
            path = (base or Path.cwd()) / path
        try:
            path = path.resolve()
        except (OSError, ValueError):
            pass
        return Reference(f"{path}:{name}", name, path, None)
    if not _MODULE.match(target) or any(keyword.iskeyword(p) for p in target.split(".")):
        raise LawError(f"{text!r}: {target!r} is neither a .py file nor an importable module "
                       "name (package.module)")
    return Reference(text, name, None, target)


_modules: dict[tuple[str, str], types.ModuleType] = {}
_lock = threading.Lock()


def _read(path: Path, ref: str) -> bytes:
    if not path.exists():
        raise LawError(f"{ref}: no such file {path}")
    if not path.is_file():
        raise LawError(f"{ref}: {path} is not a file")
    try:
        if path.stat().st_size > MAX_LAW_FILE:
            raise LawError(f"{ref}: {path} is larger than {MAX_LAW_FILE // 2**20} MiB")
        return path.read_bytes()
    except OSError as e:
        raise LawError(f"{ref}: cannot read {path}: {e.strerror or e}") from None


def _import_file(path: Path, data: bytes, sha: str, ref: str) -> types.ModuleType:
    """The module of the file's content ``data`` (one per path and content:
    a changed file is imported afresh)."""
    key = (str(path), sha)
    with _lock:
        mod = _modules.get(key)
        if mod is not None:
            return mod
        name = f"colswarm_user_law_{sha[:16]}_{re.sub(r'[^A-Za-z0-9_]', '_', path.stem)}"
        mod = types.ModuleType(name)
        mod.__file__ = str(path)
        sys.modules[name] = mod  # for dataclasses, pickling and numba's caching of its functions
        try:
            code = compile(data, str(path), "exec")
            exec(code, mod.__dict__)  # noqa: S102 - the user's own law file, named in the scenario
        except BaseException as e:
            sys.modules.pop(name, None)
            if isinstance(e, KeyboardInterrupt):
                raise
            raise LawError(f"{ref}: importing {path} failed: {type(e).__name__}: {e}",
                           traceback.format_exc()) from None
        _modules[key] = mod
        return mod


@dataclass(frozen=True)
class Source:
    """Where a user law comes from: what the manifest records and the content
    key hashes (a changed file is a changed law)."""

    reference: str  # as the scenario holds it (an absolute path for a file)
    file: str  # the file it is defined in ("" if unknown)
    file_sha256: str  # of the file's bytes ("" if unknown)
    source: str  # the function's source ("" if not available)

    def record(self) -> dict[str, str]:
        return {"reference": self.reference, "file": self.file, "file_sha256": self.file_sha256,
                "source_sha256": hashlib.sha256(self.source.encode()).hexdigest(),
                "source": self.source}


def resolve(text: str, base: Path | None = None) -> tuple[Callable[..., Any], Source]:
    """The function a reference names and where it comes from (LawError naming
    the file or module and the function if it cannot be had)."""
    ref = parse_reference(text, base)
    sha = ""
    file = ""
    if ref.path is not None:
        data = _read(ref.path, ref.text)
        sha = hashlib.sha256(data).hexdigest()
        mod = _import_file(ref.path, data, sha, ref.text)
        file = str(ref.path)
    else:
        try:
            mod = importlib.import_module(str(ref.module))
        except BaseException as e:
            if isinstance(e, KeyboardInterrupt):
                raise
            raise LawError(f"{ref.text}: importing module {ref.module} failed: "
                           f"{type(e).__name__}: {e}", traceback.format_exc()) from None
        file = str(getattr(mod, "__file__", "") or "")
        if file and Path(file).is_file():
            sha = hashlib.sha256(Path(file).read_bytes()).hexdigest()
    if not hasattr(mod, ref.name):
        found = sorted(k for k, v in vars(mod).items()
                       if callable(v) and not k.startswith("_") and
                       getattr(v, "__module__", None) == mod.__name__)[:8]
        raise LawError(f"{ref.text}: {ref.where} defines no {ref.name!r}" +
                       (f" (its functions: {', '.join(found)})" if found else ""))
    fn = getattr(mod, ref.name)
    if not callable(fn):
        raise LawError(f"{ref.text}: {ref.name} is a {type(fn).__name__}, not a function")
    try:
        src = inspect.getsource(getattr(fn, "py_func", fn))
    except (OSError, TypeError):
        src = ""
    return fn, Source(ref.text, file, sha, src)


# ----------------------------------------------------------------- signatures
def _signature(fn: Callable[..., Any], where: str, positional: tuple[str, ...],
               context: Mapping[str, str], params: Mapping[str, float]
               ) -> tuple[tuple[str, ...], bool]:
    """The keyword names ``fn`` takes (a subset of context and params) and
    whether it takes **kwargs; LawError for a signature it cannot be called with."""
    try:
        sig = inspect.signature(getattr(fn, "py_func", fn))
    except (TypeError, ValueError):
        raise LawError(f"{where}: its signature cannot be read (write it as a Python "
                       "function)") from None
    ps = list(sig.parameters.values())
    lead = [p for p in ps if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    need = ", ".join(positional)
    if len(lead) < len(positional) and not any(p.kind == p.VAR_POSITIONAL for p in ps):
        raise LawError(f"{where}: takes {len(lead)} positional argument"
                       f"{'s' if len(lead) != 1 else ''}; it must take {need} first, then "
                       f"keywords ({', '.join(context)})")
    names: list[str] = []
    var_kw = False
    known = {**context, **params}
    for p in lead[len(positional):] + [p for p in ps if p.kind == p.KEYWORD_ONLY]:
        if p.kind == p.POSITIONAL_ONLY:
            if p.default is p.empty:
                raise LawError(f"{where}: parameter {p.name!r} is positional-only: after "
                               f"{need} it can be given keywords only")
            continue
        if p.name in known:
            names.append(p.name)
        elif p.default is p.empty:
            raise LawError(f"{where}: parameter {p.name!r} is neither one a law receives "
                           f"({', '.join(context)}) nor one of [control.params] "
                           f"({', '.join(params) or 'none given'})")
    var_kw = any(p.kind == p.VAR_KEYWORD for p in ps)
    return tuple(names), var_kw


# ----------------------------------------------------------------- checks
def _as_values(value: Any, what: str, n: int, where: str) -> np.ndarray:
    """``value`` as a float64 (n,) array, or LawError saying what was wrong."""
    if isinstance(value, (np.ndarray, np.generic)):
        arr = value
    elif isinstance(value, (list, tuple)):
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError):
            raise LawError(f"{where}: returned a ragged {type(value).__name__} for {what}, "
                           f"expected a float array of shape ({n},)") from None
    else:
        raise LawError(f"{where}: returned {type(value).__name__} for {what}, expected a "
                       f"float array of shape ({n},)")
    if arr.dtype.kind not in "fiub":
        raise LawError(f"{where}: returned dtype {arr.dtype} for {what}, expected real numbers "
                       "(float64)")
    if arr.shape != (n,):
        raise LawError(f"{where}: returned shape {arr.shape} for {what}, expected ({n},)")
    # a copy of its own, C-contiguous and writable (a law may return a read-only
    # or strided view, or an array it keeps and changes later)
    arr = np.array(arr, dtype=np.float64, order="C", copy=True)
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise LawError(f"{where}: returned {int(bad.sum())} non-finite value"
                       f"{'s' if bad.sum() != 1 else ''} in {what} (the first at index {i}: "
                       f"{arr[i]})")
    return arr


def _read_only(value: Any) -> Any:
    """An array as a read-only view (a law cannot change what it is given, which
    the differences and the projections after it still use); others as they are."""
    if isinstance(value, np.ndarray) and value.flags.writeable:
        value = value.view()
        value.flags.writeable = False
    return value


def _call(fn: Callable[..., Any], args: tuple, kw: dict[str, Any], where: str) -> Any:
    args = tuple(_read_only(a) for a in args)
    kw = {k: _read_only(v) for k, v in kw.items()}
    try:
        return fn(*args, **kw)
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # noqa: BLE001 - the user's code (sys.exit too): one line
        # the law's own frames (this call's left out)
        here = e.__traceback__
        tb = "".join(traceback.format_exception(type(e), e, here.tb_next if here else None))
        raise LawError(f"{where}: raised {type(e).__name__}: {e}", tb) from None


@dataclass(frozen=True)
class _UserLaw:
    """What both kinds share: the function, its keywords, where it comes from."""

    name: str  # the reference, as the scenario holds it
    function: Callable[..., Any] = field(repr=False)
    names: tuple[str, ...]  # the keywords it takes (context and params)
    var_kw: bool
    params: Mapping[str, float]
    source: Source | None = field(repr=False, default=None)

    user = True

    @property
    def label(self) -> str:
        """file.py:name (the file's name without its folder), or module:name."""
        if self.source is not None and self.source.file and \
                self.name.startswith(self.source.file + ":"):
            return f"{Path(self.source.file).name}:{self.name.rsplit(':', 1)[1]}"
        return self.name

    @property
    def equation(self) -> str:
        return self.label

    @property
    def title(self) -> str:
        return f"your law {self.label}"

    @property
    def parameters(self) -> tuple[str, ...]:
        """The [control.params] it takes (shown on the parameter line of videos)."""
        return tuple(n for n in self.names if n in self.params)

    @property
    def taken(self) -> set[str]:
        """Every keyword its functions take (all of them for ``**kwargs``)."""
        if self.var_kw or getattr(self, "hessian_var_kw", False):
            return {*WEIGHT_CONTEXT, *POTENTIAL_CONTEXT, *self.params}
        return {*self.names, *getattr(self, "hessian_names", ())}

    def _keywords(self, context: Mapping[str, Any], names: tuple[str, ...] | None = None,
                  var_kw: bool | None = None) -> dict[str, Any]:
        """The keywords of a call: those its signature names (``names``, default
        the law's), out of ``context`` and the params."""
        every = {**context, **self.params}
        if self.var_kw if var_kw is None else var_kw:
            return every
        wanted = self.names if names is None else names
        missing = [n for n in wanted if n not in every]
        if missing:
            raise LawError(f"{self.name}: no value for {', '.join(map(repr, missing))} in the "
                           f"context given ({', '.join(sorted(context)) or 'none'})")
        return {n: every[n] for n in wanted}


@dataclass(frozen=True)
class UserWeight(_UserLaw):
    """A weight law of your own (the table's WeightLaw for a user function)."""

    gated_by_rho = False

    @classmethod
    def of(cls, fn: Callable[..., Any], reference: str, params: Mapping[str, float] | None = None,
           source: Source | None = None) -> UserWeight:
        params = dict(params or {})
        names, var_kw = _signature(fn, reference, ("dist",), WEIGHT_CONTEXT, params)
        return cls(reference, fn, names, var_kw, params, source)

    @property
    def needs_detection(self) -> bool:
        """It asks for ``detecting`` (or takes ``**kwargs``): a_ij may differ from a_ji."""
        return self.var_kw or "detecting" in self.names

    def weights(self, dist: np.ndarray, context: Mapping[str, Any]) -> np.ndarray:
        """a (E,) at the directed edges' lengths ``dist`` (E,), checked."""
        out = _call(self.function, (dist,), self._keywords(context), self.name)
        return _as_values(out, "the weights", len(dist), self.name)

    def __call__(self, dist: np.ndarray, *, d: float, rho: float, sigma: float,
                 detecting: np.ndarray, gate: bool = False) -> np.ndarray:
        """As WeightLaw.__call__ (dist and detecting per directed edge)."""
        a = self.weights(dist, {"d": d, "rho": rho, "sigma": sigma, "detecting": detecting})
        return np.where(dist <= rho, a, 0.0) if gate else a


@dataclass(frozen=True)
class UserPotential(_UserLaw):
    """An obstacle potential of your own (the table's ObstaclePotential for a
    user function), with its gradient and Hessian in r."""

    hessian_function: Callable[..., Any] | None = field(repr=False, default=None)
    #: the Hessian function's reference and keywords (its own signature)
    hessian_name: str = ""
    hessian_names: tuple[str, ...] = ()
    hessian_var_kw: bool = False
    #: where the Hessian function comes from (hashed apart from the potential's file)
    hessian_source: Source | None = field(repr=False, default=None)

    angle_weighted = False
    elliptic = False

    @classmethod
    def of(cls, fn: Callable[..., Any], reference: str, params: Mapping[str, float] | None = None,
           source: Source | None = None, hessian: Callable[..., Any] | None = None,
           hessian_reference: str = "", hessian_source: Source | None = None) -> UserPotential:
        params = dict(params or {})
        names, var_kw = _signature(fn, reference, ("dx", "dy"), POTENTIAL_CONTEXT, params)
        h_names: tuple[str, ...] = ()
        h_var_kw = False
        if hessian is not None:
            hessian_reference = hessian_reference or f"{reference} (its Hessian)"
            h_names, h_var_kw = _signature(hessian, hessian_reference, ("dx", "dy"),
                                           POTENTIAL_CONTEXT, params)
        return cls(reference, fn, names, var_kw, params, source, hessian, hessian_reference,
                   h_names, h_var_kw, hessian_source)

    @property
    def description(self) -> str:
        return f"{self.label} (your own)"

    def _values(self, dx: np.ndarray, dy: np.ndarray, kw: dict[str, Any]
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        out = _call(self.function, (dx, dy), kw, self.name)
        n = len(dx)
        if isinstance(out, list) and len(out) == 3 and all(
                isinstance(v, np.ndarray) and v.ndim == 1 for v in out):
            out = tuple(out)  # [V, dV/dx, dV/dy]
        if isinstance(out, tuple):
            if len(out) != 3:
                raise LawError(f"{self.name}: returned a tuple of {len(out)}, expected "
                               "(V, dV/dx, dV/dy) or V alone")
            return (_as_values(out[0], "V", n, self.name), _as_values(out[1], "dV/dx", n, self.name),
                    _as_values(out[2], "dV/dy", n, self.name))
        return _as_values(out, "V", n, self.name), None, None

    def evaluate(self, dx: np.ndarray, dy: np.ndarray, context: Mapping[str, Any]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(V, dV/dx, dV/dy), each (M,), at the offsets (dx, dy), the rest of the
        shape (``context``) frozen; the gradient by central differences of V
        where the law returns V alone (step GRADIENT_STEP * max(1, ``|r|``))."""
        kw = self._keywords(context)
        V, gx, gy = self._values(dx, dy, kw)
        if gx is None or gy is None:
            h = GRADIENT_STEP * np.maximum(1.0, np.hypot(dx, dy))
            gx = (self._values(dx + h, dy, kw)[0] - self._values(dx - h, dy, kw)[0]) / (2.0 * h)
            gy = (self._values(dx, dy + h, kw)[0] - self._values(dx, dy - h, kw)[0]) / (2.0 * h)
            if V.any() and not gx.any() and not gy.any():
                raise LawError(f"{self.name}: V does not change with dx, dy at any robot, so it "
                               "pushes none: write it in dx, dy (dist, theta and the rest are "
                               "frozen at p[k], as (26) freezes the shape)")
        return V, gx, gy

    def potential(self, dx: np.ndarray, dy: np.ndarray, context: Mapping[str, Any]) -> np.ndarray:
        """V (M,) alone."""
        return self._values(dx, dy, self._keywords(context))[0]

    def hessian(self, dx: np.ndarray, dy: np.ndarray, context: Mapping[str, Any]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(V_xx, V_xy, V_yy), each (M,), in r with the shape frozen: from the
        Hessian function if one is given; else central differences of the law's
        gradient (step GRADIENT_STEP * max(1, ``|r|``), the mixed term averaged), or
        second differences of V where it returns V alone (step HESSIAN_STEP *
        max(1, ``|r|``))."""
        n = len(dx)
        if self.hessian_function is not None:
            where = self.hessian_name
            out = _call(self.hessian_function, (dx, dy),
                        self._keywords(context, self.hessian_names, self.hessian_var_kw), where)
            if not isinstance(out, (tuple, list)) or len(out) != 3:
                what = (f"a {type(out).__name__} of {len(out)}" if isinstance(out, (tuple, list))
                        else type(out).__name__)
                raise LawError(f"{where}: returned {what}, expected (V_xx, V_xy, V_yy)")
            return (_as_values(out[0], "V_xx", n, where), _as_values(out[1], "V_xy", n, where),
                    _as_values(out[2], "V_yy", n, where))
        kw = self._keywords(context)
        scale = np.maximum(1.0, np.hypot(dx, dy))
        V, gx, _ = self._values(dx, dy, kw)
        if gx is not None:
            h = GRADIENT_STEP * scale
            _, gx_p, gy_p = self._values(dx + h, dy, kw)
            _, gx_m, gy_m = self._values(dx - h, dy, kw)
            _, gx_q, gy_q = self._values(dx, dy + h, kw)
            _, gx_r, gy_r = self._values(dx, dy - h, kw)
            assert gx_p is not None and gx_m is not None and gx_q is not None and gx_r is not None
            assert gy_p is not None and gy_m is not None and gy_q is not None and gy_r is not None
            hxx = (gx_p - gx_m) / (2.0 * h)
            hyy = (gy_q - gy_r) / (2.0 * h)
            hxy = 0.5 * ((gy_p - gy_m) + (gx_q - gx_r)) / (2.0 * h)
            return hxx, hxy, hyy
        h = HESSIAN_STEP * scale

        def at(ox: float, oy: float) -> np.ndarray:
            return self._values(dx + ox * h, dy + oy * h, kw)[0]

        hxx = (at(1, 0) - 2.0 * V + at(-1, 0)) / (h * h)
        hyy = (at(0, 1) - 2.0 * V + at(0, -1)) / (h * h)
        hxy = (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1)) / (4.0 * h * h)
        return hxx, hxy, hyy


def pair_context(diff: np.ndarray, dist: np.ndarray, detected: np.ndarray, *, ko: np.ndarray,
                 sigma_o: np.ndarray, R: np.ndarray, r: float, D: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """The (robot, obstacle) pairs a user potential is called on, those detected
    (``detected`` (N, c) of (18)), row by row: their rows, columns, dx, dy (of
    ``diff`` (N, c, 2)) and the POTENTIAL_CONTEXT (``dist`` (N, c) the distance,
    signed for cores; ``ko, sigma_o, R`` (c,) per obstacle), the shape frozen as
    (26) freezes it."""
    rows, cols = np.nonzero(detected)
    dx = diff[rows, cols, 0]
    dy = diff[rows, cols, 1]
    s = dist[rows, cols]
    theta = relative_angle(diff[rows, cols], np.abs(s))  # (23)
    ctx = {"ko": ko[cols], "sigma_o": sigma_o[cols], "R": R[cols], "theta": theta,
           "ah": np.ones(len(rows)), "dist": s, "robot": rows, "obstacle": cols, "r": r, "D": D}
    return rows, cols, dx, dy, ctx


# ----------------------------------------------------------------- loading
def check_params(params: Any, where: str = "control.params") -> dict[str, float]:
    """The [control.params] table: names that can be keywords, values finite numbers."""
    if params is None:
        return {}
    if not isinstance(params, Mapping):
        raise LawError(f"{where}: must be a table of name = number, got {type(params).__name__}")
    out: dict[str, float] = {}
    for key, value in params.items():
        if not isinstance(key, str) or not key.isidentifier() or keyword.iskeyword(key):
            raise LawError(f"{where}: {key!r} is not a name a function can take as a keyword")
        if key in WEIGHT_CONTEXT or key in POTENTIAL_CONTEXT:
            raise LawError(f"{where}.{key}: the laws receive {key!r} already (a weight law: "
                           f"{', '.join(WEIGHT_CONTEXT)}; a potential: "
                           f"{', '.join(POTENTIAL_CONTEXT)}); name it otherwise")
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer,
                                                                         np.floating)):
            raise LawError(f"{where}.{key}: must be a finite number, got "
                           f"{type(value).__name__}")
        try:
            v = float(value)
        except OverflowError:
            v = math.inf
        if not math.isfinite(v):
            raise LawError(f"{where}.{key}: must be a finite number, got {value!r}")
        out[key] = v
    return out


def load_weight(text: str, params: Mapping[str, float] | None = None,
                base: Path | None = None) -> UserWeight:
    """The weight law a reference names, its signature checked."""
    fn, src = resolve(text, base)
    return UserWeight.of(fn, src.reference, params, src)


def load_potential(text: str, params: Mapping[str, float] | None = None,
                   base: Path | None = None, hessian: str | None = None) -> UserPotential:
    """The obstacle potential a reference names (and its optional Hessian
    function), its signature checked."""
    fn, src = resolve(text, base)
    if not hessian:
        return UserPotential.of(fn, src.reference, params, src)
    hfn, hsrc = resolve(hessian, base)
    return UserPotential.of(fn, src.reference, params, src, hfn, hsrc.reference, hsrc)


def unused_params(params: Mapping[str, float], laws: list[_UserLaw]) -> list[str]:
    """The [control.params] that no user law takes (a typo, most likely)."""
    taken = {n for law in laws for n in law.taken}
    return [k for k in params if k not in taken]
