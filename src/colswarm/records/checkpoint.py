"""checkpoint.npz: the full state of a run at the top of a step, to resume it.

``colswarm run --resume``, a tune study's stages and run_into continue a run
from it with the same records, bit for bit, as an uninterrupted run.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..scene.shapes import extra_pieces
from ..world import check_engine_state
from .errors import RunFolderError
from .folder import CHECKPOINT
from .outputs import atomic_write

#: seconds of wall time between checkpoints when run.checkpoint_every = 0
CHECKPOINT_SECONDS = 60.0


def check_resume_state(sc: Any, state: dict[str, np.ndarray], path: Path) -> None:
    """Refuse a checkpoint whose arrays do not fit its own scenario (a damaged or
    edited file): the compiled kernels would otherwise read past them."""
    from ..metrics import COLUMNS as METRIC_COLUMNS
    from ..simulate import PARTS

    n, steps = sc.n_robots, sc.run.steps

    def bad(what: str) -> RunFolderError:
        return RunFolderError(f"{path}: {what}; it does not fit its scenario ({n} robots, "
                              f"{steps} steps) and cannot be resumed")

    try:
        k = int(state["k"])
    except (TypeError, ValueError):
        raise bad("step k is not an integer") from None
    if not 0 <= k <= steps:
        raise bad(f"step k = {k} is outside 0..{steps}")
    shapes = {"p": (n, 2), "rows": (k, len(METRIC_COLUMNS)), "part_times": (k, len(PARTS)),
              "step_wall": (k,)}
    if "prev_u" in state:
        shapes["prev_u"] = (n, 2)
    if "metrics/prev_p" in state:
        shapes["metrics/prev_p"] = (n, 2)
    for key, shape in shapes.items():
        arr = state.get(key)
        if arr is None or arr.shape != shape or arr.dtype.kind not in "fi":
            got = "missing" if arr is None else f"{arr.dtype} {arr.shape}"
            raise bad(f"{key} is {got}, not {shape}")
    if not np.all(np.isfinite(state["p"])):
        raise bad("positions p are not finite")
    rec, frames = state.get("recorded"), state.get("frames")
    if rec is None or frames is None or rec.ndim != 1 or frames.shape != (len(rec), n, 2) \
            or (len(rec) and (rec.min() < 0 or rec.max() > k)):
        raise bad("recorded frames and their steps do not match")
    for key in ("contacts_rr", "contacts_ro"):
        arr = state.get(key)
        if arr is None or arr.ndim != 2 or arr.shape[1] != 2 or (arr.size and (
                arr.min() < 0 or arr.max() >= n + len(sc.obstacles))):
            raise bad(f"{key} is not a list of index pairs")
    st = state.get("stab_rows")
    if st is None or st.ndim != 2 or st.shape[1] != 5:
        raise bad("stab_rows is not (analysed steps, 5)")
    for key in ("metrics/lat_sign", "metrics/ever_near", "metrics/stall", "metrics/prev_dp"):
        arr = state.get(key)
        if arr is not None and (arr.ndim < 1 or arr.shape[0] != n):
            raise bad(f"{key} has shape {arr.shape}, not {n} robots")
    # the engine's contact state (World.engine_state); a resolve run needs it
    engine = {key[len("engine/"):]: v for key, v in state.items() if key.startswith("engine/")}
    if engine or (sc.run.contacts == "resolve" and k > 0):
        try:
            check_engine_state(engine, n, len(sc.obstacles), sc.run.contacts, where=str(path),
                               pieces=extra_pieces(sc.obstacles))
        except ValueError as e:
            raise RunFolderError(f"{e}; it cannot be resumed") from None


def write_checkpoint(out: Path, state: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """The full state of a run at the top of a step, atomically."""
    arrays: dict[str, Any] = dict(state)
    arrays["meta"] = np.array(json.dumps(meta))

    def write(fh: Any) -> None:
        np.savez(fh, **arrays)

    atomic_write(Path(out) / CHECKPOINT, write)


def load_checkpoint(folder: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    path = Path(folder) / CHECKPOINT
    if not path.is_file():
        raise RunFolderError(f"{folder}: no {CHECKPOINT} (nothing to resume: the run finished, "
                             "or was stopped before its first checkpoint)")
    try:
        with np.load(path, allow_pickle=False) as z:
            state = {k: z[k] for k in z.files}
        meta = json.loads(str(state.pop("meta")))
        if not isinstance(meta, dict) or not {"scenario", "contacts", "stability_every"} <= set(meta):
            raise KeyError("meta")
        for key in ("k", "p", "rows"):
            if key not in state:
                raise KeyError(key)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise RunFolderError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e}); "
                             "it cannot be resumed") from None
    return meta, state
