"""The MP4 files of colswarm.viz.render: frames streamed through imageio.

``VideoWriter`` hands each frame to imageio's FFMPEG plugin (``imageio.v2.get_writer``,
whose backend is imageio-ffmpeg: the ffmpeg binary it ships, in its own process)
one by one, never holding the video in memory.  A frame is the pygame surface's
own 32-bit buffer, rows of B, G, R, X bytes: given to imageio as an (H, W, 4)
array over those bytes (no copy), and to ffmpeg as ``bgr0`` (the plugin would
call four channels ``rgba``; ``-pix_fmt bgr0`` among the input parameters is
the last word), which converts it to yuv420p H.264 (libx264, crf 23, the
preset asked for, ``+faststart``).

The MP4 is written to a temporary file beside the target,
``.NAME.<host>.<pid>.<random>.tmp.mp4``, and renamed when complete; a writer
that starts removes the temporary files of the same NAME left by dead
processes of its host (a kill -9, a crash), never those of a live one.  No
video is written over a file colswarm did not write, or one of its own
changed since (records.output_problem: the folder's ledger
``.colswarm-outputs.json``): refused before the work (RenderError naming the
file), or, for a file made there while a video was encoded, the video takes
the first free name ``NAME-2.mp4``, ``NAME-3.mp4``, ...

Every name here is importable from colswarm.viz.render as before the move.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import struct
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..records import (
    OutputError,
    alive,
    default_mode,
    host_tag,
    output_problem,
    place_new,
    place_output,
    writable_folder,
)
from ..records import remove_stale_temps as remove

TEMP_SUFFIX = ".tmp.mp4"
# what ffmpeg is told besides the codec, the pixel formats, the size and the fps
CRF = "23"
MOVFLAGS = "+faststart"  # the index (moov) before the media: playable while loading


class RenderError(ValueError):
    """Bad video options or an unwritable video path."""


def check_video_path(path: Path, option: str = "--video", new_name: bool = False) -> Path:
    """``path`` as a video to write, or a RenderError naming ``option``: among
    others, a file there that colswarm did not write (records.output_problem:
    another program's, or one of ours changed since) is never written over.
    With ``new_name`` (the viewer's recordings) an existing file is no
    obstacle: the video takes the first free name like it."""
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise RenderError(f"{option} {path}: the file name must end in .mp4")
    if path.is_dir():
        raise RenderError(f"{option} {path}: is a folder")

    problem = writable_folder(path.parent)
    if problem:
        raise RenderError(f"{option} {path}: cannot be written ({problem})")
    if not new_name:
        try:
            problem = output_problem(path, _remedy(option))
        except OutputError as e:  # the folder's ledger is not colswarm's
            problem = str(e)
        if problem:
            raise RenderError(f"{option} {problem}")
    return path


def _remedy(option: str) -> str:
    return f"move or rename it, or give {option} another file name"


def _host_tag() -> str:
    """This host's name as it appears in a temporary file's name (records.host_tag)."""

    return host_tag()


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (records.alive)."""

    return alive(pid)


def remove_stale_temps(path: Path) -> list[Path]:
    """Remove the temporary files of video ``path`` (same folder, same name,
    ``.STEM.<host>.<pid>.<random>.tmp.mp4``) left by processes of this host that
    are gone: a kill -9, a crash or a power cut leaves them, and nothing else
    would.  A live process's file is kept (its pid may be reused by an
    unrelated process: then the file is kept too).  The same mechanism as
    every other colswarm write's (records.remove_stale_temps)."""

    path = Path(path)
    return remove(path.parent, [path.stem], TEMP_SUFFIX)


def mp4_complete(path: Path) -> bool:
    """Whether the file's top-level MP4 boxes run exactly to its end and include
    the index (moov) and the media (mdat): ffmpeg's exit status is not reported
    through imageio, and an encoder killed or out of space mid-file leaves a
    truncated or index-less file."""
    size, pos, kinds = path.stat().st_size, 0, set()
    with open(path, "rb") as fh:
        while pos < size:
            fh.seek(pos)
            head = fh.read(8)
            if len(head) < 8:
                return False
            n, kind = struct.unpack(">I4s", head)
            if n == 1:  # a 64-bit size follows
                ext = fh.read(8)
                if len(ext) < 8:
                    return False
                n = struct.unpack(">Q", ext)[0]
            elif n == 0:  # to the end of the file
                n = size - pos
            if n < 8:
                return False
            kinds.add(kind)
            pos += n
    return pos == size and {b"moov", b"mdat"} <= kinds


def _imageio() -> Any:
    """imageio's v2 API (its streaming writers), or a RenderError saying what to install."""
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401 - the FFMPEG plugin's backend
    except ImportError as e:  # pragma: no cover - depends on the install
        raise RenderError(f"video needs imageio and imageio-ffmpeg ({e}); "
                          f"pip install 'colswarm'") from None
    return iio


def _check_ffmpeg() -> None:
    """Fail now, not at the first frame, where there is no ffmpeg to start:
    imageio starts it with the first frame."""
    import imageio_ffmpeg

    exe = imageio_ffmpeg.get_ffmpeg_exe()  # RuntimeError where there is none
    if shutil.which(exe) is None:  # IMAGEIO_FFMPEG_EXE naming no program
        raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), exe)


def open_writer(path: Path, fps: int, preset: str) -> Any:
    """imageio's FFMPEG writer of the MP4 ``path`` for frames given as (H, W, 4)
    uint8 arrays of B, G, R, X bytes: libx264, yuv420p, crf 23, ``preset``,
    ``+faststart``, no resizing (the sizes are multiples of 16), ffmpeg's own log
    off (a failure is reported by VideoWriter, in one line)."""
    return _imageio().get_writer(
        str(path), format="FFMPEG", mode="I", fps=fps, codec="libx264",
        pixelformat="yuv420p", quality=None, bitrate=None, macro_block_size=16,
        ffmpeg_log_level="quiet", input_params=["-pix_fmt", "bgr0"],
        output_params=["-preset", preset, "-crf", CRF, "-movflags", MOVFLAGS],
    )


class VideoWriter:
    """Streams frames to an MP4 (H.264, yuv420p) in a temporary file beside
    ``path``, ``.NAME.<host>.<pid>.<random>.tmp.mp4``; renamed into place by
    ``close()``, removed by ``abort()`` and on any failure.  A failure to write
    (disk full, ffmpeg gone) is an OSError naming ``path``, one line.
    ``write(raw)`` takes a frame of ``size`` as B, G, R, X bytes (a pygame
    32-bit surface's buffer: FrameRenderer.raw)."""

    def __init__(self, path: Path, size: tuple[int, int], fps: int, preset: str = "veryfast",
                 new_name: bool = False):
        self.path = check_video_path(path, new_name=new_name)
        self.new_name = new_name
        self.size = (int(size[0]), int(size[1]))
        remove_stale_temps(self.path)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.{_host_tag()}.{os.getpid()}.",
                                   suffix=TEMP_SUFFIX, dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self.frames = 0
        try:
            _imageio()  # a missing package, then a missing ffmpeg: said now, in one line
            _check_ffmpeg()
            self._writer = open_writer(self.tmp, fps, preset)
        except Exception as e:  # noqa: BLE001 - any failure to start ffmpeg: one line
            self.tmp.unlink(missing_ok=True)
            raise self._failure(e) from None
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise

    def _failure(self, e: BaseException) -> OSError:
        """The one-line error for a failed write of the video, naming it."""
        try:
            full = shutil.disk_usage(self.path.parent).free < 1 << 20
        except OSError:
            full = False
        if full:  # ffmpeg died of it; the pipe only says "broken"
            return OSError(errno.ENOSPC, "video encoding failed: " + os.strerror(errno.ENOSPC),
                           str(self.path))
        lines = str(e).strip().splitlines()
        first = (lines[0] if lines else type(e).__name__)[:200]
        m = re.match(r"\[Errno (\d+)\] (.*)", first)
        if isinstance(e, OSError) and e.errno and e.strerror:
            code, why = e.errno, e.strerror
        elif m:  # imageio-ffmpeg re-raises the pipe's OSError as a message
            code, why = int(m[1]), m[2]
        else:
            code, why = errno.EIO, first
        if code == errno.EPIPE:
            why = "the encoder (ffmpeg) stopped"
        return OSError(code, f"video encoding failed: {why}", str(self.path))

    def write(self, raw: bytes) -> None:
        w, h = self.size
        try:
            if len(raw) != w * h * 4:  # the viewer's window resized while recording, say
                raise ValueError(f"a frame of {len(raw)} bytes, not {w}x{h} pixels of 4 bytes")
            # an (H, W, 4) view of the bytes, no copy: ffmpeg reads them as bgr0
            self._writer.append_data(np.frombuffer(raw, dtype=np.uint8).reshape(h, w, 4))
        except Exception as e:  # noqa: BLE001 - imageio raises bare IOError/OSError/others
            err = self._failure(e)
            self.abort()
            raise err from None
        self.frames += 1

    def close(self) -> Path:
        try:
            self._writer.close()  # ffmpeg finishes the file and exits
            if self.frames == 0:
                raise RenderError(f"{self.path}: no frame to write")
            if not mp4_complete(self.tmp):
                raise OSError(errno.EIO, "the encoder's output is incomplete")

            os.chmod(self.tmp, default_mode())
            if self.new_name:
                self.path = place_new(self.tmp, self.path)
            else:
                try:
                    self.path = place_output(self.tmp, self.path, _remedy("--video"))
                except OutputError:
                    # a file colswarm did not write appeared there during the
                    # render: never written over, the video takes a new name
                    self.path = place_new(self.tmp, self.path)
        except RenderError:
            self.tmp.unlink(missing_ok=True)
            raise
        except Exception as e:  # noqa: BLE001 - any failure to finish: one line, no temp left
            err = self._failure(e)
            self.tmp.unlink(missing_ok=True)
            raise err from None
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        return self.path

    def abort(self) -> None:
        try:
            self._writer.close()
        except Exception:  # noqa: BLE001, S110 - cleaning up after another error
            pass
        self.tmp.unlink(missing_ok=True)
