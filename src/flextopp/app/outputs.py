"""Output files of the command line: checked before anything is solved, written atomically
(each to a temporary file in its own folder, all renamed into place only once every one of
them is complete), so that a failure leaves no partial or stale file behind."""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path as FsPath
from typing import Callable

from ..errors import InvalidInputError, import_extra
from ..result import Plan
from .case import Output

#: figure formats (matplotlib's Agg, PDF, SVG and PS back ends)
PLOT_FORMATS = {"png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp"}

__all__ = ["FORMATS", "PLOT_FORMATS", "format_of", "with_out", "targets", "check_outputs",
           "write_outputs", "check_plots_extra"]

#: the formats of ``--out`` by file extension
FORMATS = {".csv": "csv", ".npz": "npz", ".json": "json", ".yaml": "yaml", ".yml": "yaml",
           ".mcap": "bag", ".db3": "bag"}


def format_of(path: str, field: str = "--out") -> str:
    """The output format named by ``path``'s extension; an unknown one is an input error."""
    ext = FsPath(path).suffix.lower()
    if ext not in FORMATS:
        raise InvalidInputError(field, f"unknown output format {ext or '(no extension)'!r}; "
                                f"use one of {sorted(FORMATS)}", value=path)
    return FORMATS[ext]


def with_out(output: Output, path: str) -> Output:
    """``output`` with ``--out path`` in the format of its extension."""
    fmt = format_of(path)
    return replace(output, csv=path if fmt == "csv" else output.csv,
                   npz=path if fmt == "npz" else output.npz,
                   json=path if fmt == "json" else output.json,
                   yaml=path if fmt == "yaml" else output.yaml,
                   bag=path if fmt == "bag" else output.bag)


def targets(output: Output) -> list[tuple[str, str]]:
    """(key, file name) of every output that is set."""
    return [(key, name) for key in ("csv", "npz", "yaml", "goal", "bag", "json", "plot")
            if (name := getattr(output, key)) is not None]


def bag_folder(name: str) -> FsPath:
    """The rosbag2 folder of ``bag = NAME.mcap`` (or ``.db3``): NAME."""
    return FsPath(name).with_suffix("")


def check_outputs(output: Output) -> None:
    """Every output path names a file that can be created or replaced: its folder exists
    and is writable, it is not a folder itself, and no two outputs share a file."""
    seen: dict[str, str] = {}
    for key, name in targets(output):
        field = f"output.{key}"
        p = FsPath(name)
        if name.endswith(("/", os.sep)) or p.is_dir():
            raise InvalidInputError(field, "is a folder, expected a file name", value=name)
        parent = p.parent if str(p.parent) else FsPath(".")
        if not parent.exists():
            raise InvalidInputError(field, f"folder {str(parent)!r} does not exist",
                                    value=name)
        if not parent.is_dir():
            raise InvalidInputError(field, f"{str(parent)!r} is a file, not a folder",
                                    value=name)
        if not os.access(parent, os.W_OK | os.X_OK):
            raise InvalidInputError(field, f"folder {str(parent)!r} is not writable",
                                    value=name)
        if p.exists() and not os.access(p, os.W_OK):
            raise InvalidInputError(field, "file exists and is not writable", value=name)
        if key == "plot" and p.suffix.lower().lstrip(".") not in PLOT_FORMATS:
            raise InvalidInputError(field, f"unknown figure format {p.suffix or '(none)'!r}; "
                                    f"use one of {sorted(PLOT_FORMATS)}", value=name)
        if key == "plot":
            check_plots_extra()
        if key == "bag":
            _check_bag(field, name)
            p = bag_folder(name)
        # the folder's permission bits are not the whole story (a read-only or special
        # file system, e.g. /proc): create and remove the temporary file the writer will use
        try:
            os.unlink(_temp_beside(name))
        except OSError as exc:
            raise InvalidInputError(field, f"cannot create a file in folder {str(parent)!r}: "
                                    f"{exc.strerror or exc}", value=name) from None
        real = os.path.realpath(p)
        if real in seen:
            raise InvalidInputError(field, f"same file as output.{seen[real]}", value=name)
        seen[real] = key


def _check_bag(field: str, name: str) -> None:
    """A bag needs rosbags (the ``ros`` extra), a storage by its extension, and a folder
    name that is free (rosbag2 writes a folder)."""
    from ..io.rosbag import STORAGES
    if FsPath(name).suffix.lower() not in STORAGES:
        raise InvalidInputError(field, f"a bag is NAME.mcap or NAME.db3, got "
                                f"{FsPath(name).suffix or '(no extension)'!r}", value=name)
    import_extra("rosbags.rosbag2", "a rosbag2 file (.mcap, .db3)", "ros")
    folder = bag_folder(name)
    if folder.exists():
        raise InvalidInputError(field, f"the bag folder {str(folder)!r} exists; remove it or "
                                "choose another name", value=name)


def check_plots_extra() -> None:
    """A figure needs matplotlib (the ``plots`` extra): say so before any planning."""
    import_extra("matplotlib", "a figure (--plot)", "plots")


@dataclass
class _Pending:
    target: str
    temp: str
    box: str | None = None      #: a bag's temporary folder (holding ``temp``)


def _temp_beside(target: str) -> str:
    """An empty temporary file in the target's folder (a rename within one file system is
    atomic), with the permissions a newly created file would get (mkstemp's are 0600)."""
    p = FsPath(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=p.suffix or ".tmp",
                               dir=str(p.parent) if str(p.parent) else ".")
    os.close(fd)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    return tmp


def write_outputs(plan: Plan, output: Output) -> list[str]:
    """Write every output of ``output`` for ``plan`` (which has a trajectory): all to
    temporary files first, then renamed into place; on any failure none is left behind.
    Returns one line per written file."""
    pending: list[_Pending] = []
    lines: list[str] = []
    try:
        writers: dict[str, Callable[[str], object]] = {}
        if output.csv or output.npz or output.yaml or output.bag or output.goal:
            traj = plan.sample(output.rate)
            sfx = output.motor_suffix
            writers.update(csv=traj.to_csv, npz=traj.to_npz,
                           yaml=lambda f: traj.to_joint_trajectory_yaml(
                               f, ros1=output.ros1, motor_suffix=sfx),
                           goal=lambda f: traj.to_follow_joint_trajectory_goal(
                               f, motor_suffix=sfx))
        if output.bag:
            from ..io.rosbag import STORAGES, write_rosbag
            storage = STORAGES[FsPath(output.bag).suffix.lower()]
            writers["bag"] = lambda f: write_rosbag(traj, f, storage=storage,
                                                    motor_suffix=output.motor_suffix)
        writers["json"] = plan.to_json
        if output.plot:
            from ..io.plots import plot_plan
            writers["plot"] = lambda f: plot_plan(plan, f, x=output.plot_x)
        for key, target in targets(output):
            if key == "bag":        # a folder: written inside a temporary one beside it
                folder = bag_folder(target)
                box = tempfile.mkdtemp(prefix=f".{folder.name}.",
                                       dir=str(folder.parent) if str(folder.parent) else ".")
                pending.insert(0, _Pending(str(folder), os.path.join(box, folder.name), box))
                try:
                    writers[key](pending[0].temp)
                except (InvalidInputError, OSError):
                    raise
                except Exception as exc:    # rosbags' WriterError, sqlite3's own
                    raise InvalidInputError("output.bag", f"cannot write the bag: {exc}; "
                                            "no output was written", value=target) from None
                lines.append(f"bag (rosbag2, {FsPath(target).suffix.lstrip('.')}) at "
                             f"{output.rate:g} Hz: {folder}")
                continue
            tmp = _temp_beside(target)
            pending.append(_Pending(target, tmp))
            if key == "npz":
                # numpy appends .npz to a name without it: give it the temporary name as is
                with open(tmp, "wb") as fh:
                    writers[key](fh)  # type: ignore[arg-type]
            else:
                writers[key](tmp)
            rate = f" at {output.rate:g} Hz" if key in ("csv", "npz", "yaml", "goal") else ""
            lines.append(f"{key}{rate}: {target}")
        for p in pending:                      # a bag first (it alone can meet a folder)
            if p.box is not None and os.path.lexists(p.target):
                raise InvalidInputError("output.bag", f"the bag folder {p.target!r} appeared "
                                        "while planning; no output was written",
                                        value=p.target)
            os.replace(p.temp, p.target)
            if p.box is not None:
                os.rmdir(p.box)
        pending.clear()
        return lines
    except OSError as exc:
        # (the folders were checked before planning; a disk that fills up, say)
        raise InvalidInputError("output", f"cannot write {exc.filename or 'an output'}: "
                                f"{exc.strerror or exc}; no output was written",
                                value=str(exc.filename)) from None
    finally:
        for p in pending:
            try:
                if p.box is not None:
                    shutil.rmtree(p.box, ignore_errors=True)
                else:
                    os.unlink(p.temp)
            except OSError:
                pass
