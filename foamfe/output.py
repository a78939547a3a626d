"""Results writers: load curve, field snapshots, run summary, checkpoints.

Layout (INTERFACE.md), for one method in ``DIR/<method>/``::

    curve.csv          one row per converged step, appended and fsync'ed row by row
    fields.pvd         ParaView collection: one <DataSet timestep=t file=...> per snapshot
    fields/fields_NNNNN.vtu   TRI6 ("triangle6") snapshots, reference coordinates
    run.json           summary, rewritten atomically
    checkpoint.npz     last committed state, rewritten atomically

Why PVD + VTU and not XDMF: meshio's ``TimeSeriesWriter`` writes the XDMF index only
when the writer is closed, so a killed run leaves an unreadable (or absent) index next
to a half-written HDF5 file. Here every snapshot is a complete ``.vtu`` written to a
temporary name and moved into place with ``os.replace`` (atomic on POSIX), and the
``.pvd`` index is rewritten the same way after each snapshot: whatever moment a run is
killed, ``fields.pvd`` lists only complete snapshots, and ParaView reads it.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from numbers import Number
from pathlib import Path
from typing import Callable

import numpy as np

from .compat import tomllib
from .discretization import Discretization

logger = logging.getLogger(__name__)

CURVE_COLUMNS = ("t", "displacement", "force", "newton_iters", "wall_time")
SUMMARY_KEYS = ("method", "status", "reason", "steps", "newton_iterations", "wall_time",
                "dofs")
STATUSES = ("finished", "stopped", "interrupted", "failed", "running")
_T_TOL = 1e-12  # snapshots/rows with t <= t_checkpoint + _T_TOL survive a restart


# ---------------------------------------------------------------- atomic files

def _fsync_dir(path: Path) -> None:
    """Make a rename durable (best effort: not every platform can open a directory)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: the process's umask (read once: reading it means setting it)
_UMASK = _umask()


def atomic_replace(path: Path, write_to: Callable[[Path], None]) -> None:
    """Create ``path`` all-or-nothing: ``write_to(tmp)`` writes a temporary file in
    the same directory, which is fsync'ed and moved onto ``path`` with ``os.replace``
    (atomic on POSIX); on any error the temporary file is removed and ``path`` is
    untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp's 0600 would hide results from others
        write_to(Path(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def atomic_write(path: Path, write: Callable[[io.IOBase], None], binary: bool = False) -> None:
    """:func:`atomic_replace` for a writer of an open file object ``write(f)``."""
    def write_to(tmp: Path) -> None:
        with open(tmp, "wb" if binary else "w", **({} if binary else {"newline": ""})) as f:
            write(f)
    atomic_replace(path, write_to)


def write_case_toml(out: Path, text: str) -> Path:
    """Write the case as run, atomically.

    Parameters
    ----------
    out : the results directory ``DIR`` (the file becomes ``DIR/case.toml``) or a path
        ending in ``.toml``.
    text : TOML text; it must parse (``ValueError`` otherwise), so what is on disk can
        always be run again.

    Returns
    -------
    The path written.
    """
    out = Path(out)
    path = out if out.suffix == ".toml" else out / "case.toml"
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from exc
    atomic_write(path, lambda f: f.write(text))
    return path


# ---------------------------------------------------------------- nodal projection

def project_to_nodes(disc: Discretization, values: np.ndarray, order: int = 1) -> np.ndarray:
    """Nodal values of a field known at the volume points.

    Cell by cell, the field is fitted by a polynomial of degree ``order`` (0 or 1) in
    the local L2 sense over the cell's points,

    .. math:: a_c = \\arg\\min_a \\sum_{p \\in c} w_p\\, (v_p - a \\cdot P(x_p))^2,
              \\quad P = (1, \\hat R, \\hat Z),

    evaluated at the cell's six nodes, and the nodal value is the volume-weighted
    average over the cells around the node,

    .. math:: v_I = \\frac{\\sum_{c \\ni I} V_c\\, a_c \\cdot P(x_I)}{\\sum_{c \\ni I} V_c},
              \\quad V_c = \\sum_{p \\in c} w_p .

    The averaging weights are positive (unlike a lumped TRI6 mass, whose vertex
    entries vanish), so nothing oscillates; ``order=1`` reproduces constant and linear
    fields exactly (it extrapolates from the points to the vertices, so a bounded
    quantity may overshoot its bound by the local variation across a cell);
    ``order=0`` (cell means) never leaves the range of the point values but is exact
    for constants only. Valid for FEM and EFG alike: it uses only
    ``disc.volume`` (R, Z, weight, cell) and ``disc.mesh.cells``.

    Parameters
    ----------
    disc : the discretization whose ``volume`` points carry the values.
    values : (n,) or (n, k) values at the volume points.
    order : 1 (linear fit, default) or 0 (cell mean).

    Returns
    -------
    (nn,) or (nn, k) nodal values.
    """
    pts, mesh = disc.volume, disc.mesh
    v = np.asarray(values, dtype=float)
    if v.shape[0] != pts.size:
        raise ValueError(f"project_to_nodes: {v.shape[0]} values for {pts.size} volume points")
    scalar = v.ndim == 1
    v = v.reshape(pts.size, -1)
    nc, k = len(mesh.cells), v.shape[1]
    cell, w = pts.cell, pts.weight

    # per-cell basis, centred and scaled for conditioning
    centre = mesh.nodes[mesh.cells[:, :3]].mean(axis=1)  # (nc, 2)
    h = mesh.cell_size()
    if order == 0:
        P = np.ones((pts.size, 1))
        Pn = np.ones((nc, 6, 1))
    elif order == 1:
        xi = (pts.X - centre[cell]) / h[cell, None]
        P = np.column_stack([np.ones(pts.size), xi])
        Pn = np.concatenate([np.ones((nc, 6, 1)),
                             (mesh.nodes[mesh.cells] - centre[:, None]) / h[:, None, None]],
                            axis=2)
    else:
        raise ValueError("project_to_nodes: order must be 0 or 1")
    m = P.shape[1]

    def cellsum(a: np.ndarray) -> np.ndarray:  # (n, j) -> (nc, j)
        return np.stack([np.bincount(cell, a[:, j], nc) for j in range(a.shape[1])], axis=1)

    M = cellsum((w[:, None, None] * P[:, :, None] * P[:, None, :]).reshape(pts.size, -1))
    b = cellsum((w[:, None, None] * P[:, :, None] * v[:, None, :]).reshape(pts.size, -1))
    coef = np.linalg.solve(M.reshape(nc, m, m), b.reshape(nc, m, k))  # (nc, m, k)
    at_nodes = np.matmul(Pn, coef)  # (nc, 6, k)

    V = np.bincount(cell, w, nc)
    idx = mesh.cells.ravel()
    nn = len(mesh.nodes)
    den = np.bincount(idx, np.repeat(V, 6), nn)
    if np.any(den <= 0):
        raise ValueError("project_to_nodes: a node belongs to no cell with volume points")
    wv = (V[:, None, None] * at_nodes).reshape(-1, k)
    out = np.stack([np.bincount(idx, wv[:, j], nn) for j in range(k)], axis=1) / den[:, None]
    return out[:, 0] if scalar else out


# ---------------------------------------------------------------- validation helpers

def _check_finite(name: str, value) -> None:
    if isinstance(value, (bool, np.bool_, str)):
        return
    if isinstance(value, Number) and not math.isfinite(value):
        raise ValueError(f"{name} = {value} is not finite")
    if isinstance(value, np.ndarray) and value.dtype.kind in "fc" and not np.all(np.isfinite(value)):
        raise ValueError(f"{name} holds NaN or Inf")


def _format(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))  # shortest round-trip representation
    if isinstance(value, str):
        return value
    raise TypeError(f"curve values must be numbers or strings, not {type(value).__name__}")


def _jsonable(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"run.json: cannot store {type(obj).__name__}")


# ---------------------------------------------------------------- the writer

class RunWriter:
    """All results of one method of one run, in ``out_dir / method``.

    Every file is consistent after a kill at any moment: ``curve.csv`` is appended
    and fsync'ed one row at a time (a torn last line is dropped on restart), all other
    files are replaced atomically.

    Parameters
    ----------
    out_dir : the results directory ``DIR``; files go to ``DIR/<method>/``.
    disc : the discretization (mesh, volume points, node values).
    method : "fem" or "efg" (the subdirectory name).
    restart : False starts afresh (removes this method's previous curve, snapshots,
        summary and checkpoint). True resumes: when a checkpoint with a time ``t``
        exists, the rows and snapshots written after it are dropped, so the resumed
        run appends where the checkpoint left off; without a checkpoint it starts
        afresh.
    """

    def __init__(self, out_dir: Path, disc: Discretization, method: str, restart: bool = False):
        self.disc, self.method = disc, method
        self.dir = Path(out_dir) / method
        self.dir.mkdir(parents=True, exist_ok=True)
        self.curve_path = self.dir / "curve.csv"
        self.pvd_path = self.dir / "fields.pvd"
        self.fields_dir = self.dir / "fields"
        self.summary_path = self.dir / "run.json"
        self.checkpoint_path = self.dir / "checkpoint.npz"
        self._columns: list[str] | None = None
        self._snapshots: list[tuple[float, str]] = []

        ck = self.load_checkpoint() if restart else None
        if ck is not None and "t" in ck:
            self._resume(float(ck["t"]))
        else:
            if restart:
                logger.warning("%s: no checkpoint with a time to resume from; starting afresh",
                               self.dir)
            self._clear()

    # -- set-up

    def _clear(self) -> None:
        for p in (self.curve_path, self.pvd_path, self.summary_path, self.checkpoint_path):
            p.unlink(missing_ok=True)
        if self.fields_dir.is_dir():
            for p in self.fields_dir.glob("fields_*.vtu"):
                p.unlink()

    def _resume(self, t0: float) -> None:
        header, rows = self._read_curve()
        kept = []
        if header is not None:
            it = header.index("t")
            kept = [r for r in rows if float(r[it]) <= t0 + _T_TOL]
            self._columns = header

            def write(f):
                w = csv.writer(f, lineterminator="\n")
                w.writerow(header)
                w.writerows(kept)
            atomic_write(self.curve_path, write)
        snaps = self.snapshots()
        self._snapshots = [(t, f) for t, f in snaps if t <= t0 + _T_TOL]
        for _, f in snaps[len(self._snapshots):]:
            (self.dir / f).unlink(missing_ok=True)
        self._write_pvd()
        logger.info("%s: resuming after t = %g (%d curve rows, %d snapshots kept)", self.dir,
                    t0, len(kept), len(self._snapshots))

    def _read_curve(self) -> tuple[list[str] | None, list[list[str]]]:
        if not self.curve_path.exists():
            return None, []
        text = self.curve_path.read_text()
        if text and not text.endswith("\n"):  # torn last line of a killed run
            text = text[: text.rfind("\n") + 1]
        lines = list(csv.reader(io.StringIO(text)))
        return (lines[0], lines[1:]) if lines else (None, [])

    # -- curve

    def write_step(self, row: dict) -> None:
        """Append one converged step to ``curve.csv`` and fsync it.

        Columns are ``t, displacement, force, newton_iters, wall_time``, then the extra
        keys of the first row in their insertion order; every later row must have the
        same keys. NaN and Inf are refused (``ValueError``) before anything is written.
        """
        missing = [c for c in CURVE_COLUMNS if c not in row]
        if missing:
            raise ValueError(f"curve row lacks {missing}")
        for key, value in row.items():
            _check_finite(f"curve row {key!r}", value)
        new = self._columns is None
        if new:
            self._columns = list(CURVE_COLUMNS) + [k for k in row if k not in CURVE_COLUMNS]
        elif set(row) != set(self._columns):
            raise ValueError(f"curve row keys {sorted(row)} differ from the columns "
                             f"{self._columns}")
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        if new:
            w.writerow(self._columns)
        w.writerow([_format(row[c]) for c in self._columns])
        with open(self.curve_path, "a", newline="") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())

    # -- fields

    def snapshots(self) -> list[tuple[float, str]]:
        """(t, file relative to the method directory) of the snapshots in fields.pvd."""
        if not self.pvd_path.exists():
            return []
        root = ET.parse(self.pvd_path).getroot()
        return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]

    def _write_pvd(self) -> None:
        lines = ['<?xml version="1.0"?>',
                 '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
                 "  <Collection>"]
        lines += [f'    <DataSet timestep="{t!r}" group="" part="0" file="{f}"/>'
                  for t, f in self._snapshots]
        lines += ["  </Collection>", "</VTKFile>", ""]
        atomic_write(self.pvd_path, lambda fh: fh.write("\n".join(lines)))

    def write_fields(self, t: float, u: np.ndarray, point_data: dict[str, np.ndarray],
                     node_data: dict[str, np.ndarray] | None = None) -> Path:
        """Write one snapshot at time ``t`` and list it in ``fields.pvd``.

        Points are the reference node coordinates (R, Z, 0), cells the TRI6 cells
        (VTK quadratic triangles, node order v0 v1 v2 m01 m12 m02). Point data:
        ``u`` (nn, 3) = (u_r, u_z, 0), the displacement *at the nodes*
        (``disc.displacement_at_nodes``; for EFG u_h(x_I)), and for each entry of
        ``point_data`` — arrays at the volume points such as q, p, eps_v_p, rho_rel —
        its nodal projection (:func:`project_to_nodes`). ``node_data`` holds arrays
        already at the nodes, written as they are.

        Returns
        -------
        The path of the ``.vtu`` written.
        """
        import meshio  # heavy optional import, only where fields are written

        _check_finite("t", t)
        _check_finite("u", np.asarray(u, dtype=float))
        mesh = self.disc.mesh
        nn = len(mesh.nodes)
        U = self.disc.displacement_at_nodes(np.asarray(u, dtype=float))
        data = {"u": np.column_stack([U, np.zeros(nn)])}
        for name, arr in point_data.items():
            arr = np.asarray(arr, dtype=float)
            _check_finite(name, arr)
            data[name] = project_to_nodes(self.disc, arr)
        for name, arr in (node_data or {}).items():
            arr = np.asarray(arr, dtype=float)
            if arr.shape[0] != nn:
                raise ValueError(f"node_data {name!r}: {arr.shape[0]} values for {nn} nodes")
            _check_finite(name, arr)
            data[name] = arr
        if self._snapshots and t < self._snapshots[-1][0]:
            raise ValueError(f"snapshot time {t} precedes the last one {self._snapshots[-1][0]}")

        points = np.column_stack([mesh.nodes, np.zeros(nn)])
        m = meshio.Mesh(points, [("triangle6", mesh.cells)], point_data=data)
        index = int(Path(self._snapshots[-1][1]).stem.split("_")[-1]) + 1 if self._snapshots else 0
        rel = f"fields/fields_{index:05d}.vtu"
        path = self.dir / rel
        self.fields_dir.mkdir(exist_ok=True)
        atomic_replace(path, lambda tmp: meshio.write(tmp, m, file_format="vtu"))
        self._snapshots.append((float(t), rel))
        self._write_pvd()
        logger.debug("%s: snapshot %d at t = %g", self.dir, index, t)
        return path

    # -- summary and checkpoints

    def write_summary(self, summary: dict) -> None:
        """Write ``run.json`` atomically.

        Keys: method, status (finished | stopped | interrupted | running), reason,
        steps, newton_iterations, wall_time, dofs, then any extra keys. ``method`` and
        ``dofs`` default to the writer's, ``reason`` to "". NaN and Inf are refused.
        """
        d = {"method": self.method, "dofs": self.disc.ndofs, "reason": ""}
        d.update(summary)
        missing = [k for k in SUMMARY_KEYS if k not in d]
        if missing:
            raise ValueError(f"run.json lacks {missing}")
        if d["status"] not in STATUSES:
            raise ValueError(f"run.json status {d['status']!r} is not one of {STATUSES}")
        ordered = {k: d[k] for k in SUMMARY_KEYS} | {k: v for k, v in d.items()
                                                     if k not in SUMMARY_KEYS}
        try:
            text = json.dumps(ordered, indent=2, allow_nan=False, default=_jsonable)
        except ValueError as exc:
            raise ValueError(f"run.json: {exc} (NaN or Inf refused)") from exc
        atomic_write(self.summary_path, lambda f: f.write(text + "\n"))

    def save_checkpoint(self, payload: dict[str, np.ndarray | float | int]) -> None:
        """Save a committed state to ``checkpoint.npz`` atomically (a key ``t`` lets
        :class:`RunWriter` ``restart=True`` trim the curve and snapshots)."""
        arrays = {k: np.asarray(v) for k, v in payload.items()}
        for k, a in arrays.items():
            if a.dtype == object:
                raise TypeError(f"checkpoint {k!r}: only numeric arrays and scalars")
        atomic_write(self.checkpoint_path, lambda f: np.savez(f, **arrays), binary=True)

    def load_checkpoint(self) -> dict | None:
        """The last checkpoint (0-d arrays as Python scalars), or None if there is none."""
        if not self.checkpoint_path.exists():
            return None
        try:
            with np.load(self.checkpoint_path, allow_pickle=False) as z:
                return {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile) as err:
            from .case import CaseError

            raise CaseError(self.checkpoint_path, "--restart", f"unreadable checkpoint "
                            f"({type(err).__name__}: {err})", "a checkpoint written by a "
                            "run; remove it to start this method afresh") from None
