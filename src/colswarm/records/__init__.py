"""Run folders: how a run is kept on disk, read back, reused and resumed.

A run folder holds trajectory.npz, metrics.csv, contacts.csv, manifest.json (with
``--stability`` also stability.csv; for shape "file" formation.npz; while a
run can still be resumed checkpoint.npz): colswarm.records.folder describes
each file.  The package's modules, each of one concern:

    errors      OutputError, RunFolderError
    locks       FolderLock (one writer per folder), the temporary files of
                atomic writes (host tags, pids) and their stale removal
    outputs     atomic_write, and the outputs ledger of a folder of figures,
                stills and videos (write_output: never over another's file);
                claim_output / claim_batch for the batch commands
    keys        run_key, the content key of a run's inputs (NUMERICS_VERSION)
    folder      the run folder format: write_run, start_run, mark_failed,
                read_run, load_run, the manifest
    checkpoint  checkpoint.npz: write_checkpoint, load_checkpoint,
                check_resume_state
    lifecycle   run_into: one run into its folder, from the lock to the last
                file (reuse by content key, resume from a checkpoint, nothing
                left looking as if it ran on after a failure); reusable

Every name is importable from ``colswarm.records`` as when it was one module.
"""

import sys
import types

from . import checkpoint, errors, folder, keys, lifecycle, locks, outputs
from .checkpoint import (  # noqa: F401
    CHECKPOINT_SECONDS,
    check_resume_state,
    load_checkpoint,
    write_checkpoint,
)
from .errors import (  # noqa: F401
    OutputError,
    RunFolderError,
)
from .folder import (  # noqa: F401
    _LEGACY_TEMP,
    _RUN_TEMP,
    CHECKPOINT,
    FORMATION_FILE,
    RESULT_FILES,
    RUN_FILES,
    _cpu_model,
    _overwrite_in_place,
    _own_entry,
    _read_csv,
    _write_npz,
    clear_run,
    git_revision,
    load_run,
    machine,
    manifest,
    mark_failed,
    metrics_csv,
    prepare_out_dir,
    read_manifest,
    read_run,
    remove_stale,
    run_scenario,
    stability_csv,
    start_run,
    versions,
    write_run,
)
from .keys import (  # noqa: F401
    NUMERICS_VERSION,
    _own_version,
    formation_hash,
    law_hashes,
    result_key,
    run_key,
)
from .lifecycle import (  # noqa: F401
    RESUME,
    RunOutcome,
    failure,
    reusable,
    run_into,
)
from .locks import (  # noqa: F401
    LOCK,
    TEMP_SUFFIX,
    FolderLock,
    _FolderMutex,
    _mkstemp,
    alive,
    default_mode,
    host_tag,
    remove_stale_temps,
    temp_pattern,
    writable_folder,
)
from .outputs import (  # noqa: F401
    OUTPUT_MARK,
    OUTPUTS,
    _digest,
    _is_one,
    _read_ledger,
    _record,
    _through_temp,
    atomic_write,
    claim_batch,
    claim_output,
    output_problem,
    place_new,
    place_output,
    write_output,
)

_PARTS = (errors, locks, outputs, keys, folder, checkpoint, lifecycle)

# the public functions and errors say where the public finds them (help(),
# the API pages, pickles): colswarm.records, not the module of the package
# that holds their code
for _name, _obj in list(globals().items()):
    if not _name.startswith("_") and (isinstance(_obj, types.FunctionType) or (
            isinstance(_obj, type) and issubclass(_obj, BaseException))):
        _obj.__module__ = __name__
del _name, _obj
_MISSING = object()


class _Records(types.ModuleType):
    """colswarm.records, whose names live in its modules: a name set on the
    package (a test's ``monkeypatch.setattr(records, "atomic_write", ...)``)
    is set in each of its modules that holds the same object too, so that
    their functions call the replacement, as those of the one module
    records.py was did (and the original again when it is set back)."""

    def __setattr__(self, name: str, value: object) -> None:
        old = self.__dict__.get(name, _MISSING)
        if old is not _MISSING and not isinstance(old, types.ModuleType):
            for part in _PARTS:
                if part.__dict__.get(name, _MISSING) is old:
                    setattr(part, name, value)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Records
