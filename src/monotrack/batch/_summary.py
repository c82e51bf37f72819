"""The batch summary table: one row per trial, written as CSV and Parquet.

Columns (:data:`SUMMARY_COLUMNS`, name → type), after ``trial`` and any extra manifest columns:

========================  ======  ==========================================================
``status``                str     ``done`` or ``failed``
``reused``                bool    done by an earlier run (its ``done.json``), not recomputed
``error``                 str     why it failed (empty when done)
``mass_kg``, ``sex``,     …       from the manifest
``mode``
``frames``                int     frames tracked (rows of ``track/poses.csv``)
``tracked``,              int     frames by tracker status
``predicted``, ``lost``
``rms_px_mean``,          float   RMS image residual of the matches used, pixels, over the
``rms_px_max``                    tracked frames (fit quality)
``n_points_mean``,        float   texture points / limbs used per tracked frame
``n_limbs_mean``
``cycles``                int     complete crank cycles
``cadence_rpm``           float   mean cadence over them
``w_n_j``, ``w_w_j``,     float   mean mechanical work per cycle, J (Norman, Winter, Winter
``w_wb_j``,                       with transfers between segments, internal kinetic; see
``w_internal_j``                  docs/biomech.md)
``p_n_w``, ``p_w_w``,     float   mean power over the cycles, W
``p_wb_w``,
``p_internal_w``
``w_wb_total_j``          float   Winter's work over the whole sequence, J
``crank_rms_m``           float   RMS distance of the ankle to the fitted crank circle, m
``gravity_source``        str     where the gravity direction came from
``seconds``               float   wall time of the task
``worker``                str     the dask worker that ran it
``out``                   str     the trial's output folder
========================  ======  ==========================================================

Missing values are empty cells in the CSV and nulls in Parquet.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from monotrack.batch._extra import import_extra

__all__ = ["SUMMARY_COLUMNS", "write_summary"]

SUMMARY_COLUMNS: dict[str, str] = {
    "trial": "str", "status": "str", "reused": "bool", "error": "str",
    "mass_kg": "float", "sex": "str", "mode": "str",
    "frames": "int", "tracked": "int", "predicted": "int", "lost": "int",
    "rms_px_mean": "float", "rms_px_max": "float",
    "n_points_mean": "float", "n_limbs_mean": "float",
    "cycles": "int", "cadence_rpm": "float",
    "w_n_j": "float", "w_w_j": "float", "w_wb_j": "float", "w_internal_j": "float",
    "p_n_w": "float", "p_w_w": "float", "p_wb_w": "float", "p_internal_w": "float",
    "w_wb_total_j": "float", "crank_rms_m": "float",
    "gravity_source": "str", "seconds": "float", "worker": "str", "out": "str",
}


def _columns(rows: list[dict], extra: list[str]) -> list[tuple[str, str]]:
    cols = [("trial", "str")] + [(c, "str") for c in extra]
    return cols + [(k, t) for k, t in SUMMARY_COLUMNS.items() if k != "trial"]


def _cell(value, kind: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if kind == "float":
        return "%.9g" % value
    if kind == "bool":
        return "true" if value else "false"
    return str(value)


def _clean(value, kind: str):
    if value is None:
        return None
    if kind == "float":
        v = float(value)
        return v if math.isfinite(v) else None
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    return str(value)


def write_summary(rows: list[dict], out: str | Path, extra: list[str] = (),
                  name: str = "summary") -> tuple[Path, Path]:
    """Write ``OUT/summary.csv`` and ``OUT/summary.parquet``.

    Parameters
    ----------
    rows : list of dict
        One per trial, keys from :data:`SUMMARY_COLUMNS` and ``extra`` (missing → null).
    out : str or Path
        The batch output folder.
    extra : list of str
        The manifest's extra columns, placed after ``trial``.

    Returns
    -------
    (Path, Path)
        The CSV and Parquet files (each written to a temporary name, then renamed).

    Raises
    ------
    InputError
        pyarrow (the ``batch`` extra) is not installed.
    """
    from monotrack.io import atomic_path, atomic_write

    pa = import_extra("pyarrow")
    pq = import_extra("pyarrow.parquet")

    out = Path(out)
    cols = _columns(rows, list(extra))
    csv_path, pq_path = out / f"{name}.csv", out / f"{name}.parquet"
    with atomic_write(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([c for c, _ in cols])
        for r in rows:
            w.writerow([_cell(r.get(c), t) for c, t in cols])
    types = {"str": pa.string(), "float": pa.float64(), "int": pa.int64(), "bool": pa.bool_()}
    table = pa.table({c: pa.array([_clean(r.get(c), t) for r in rows], type=types[t])
                      for c, t in cols})
    with atomic_path(pq_path) as tmp:
        pq.write_table(table, tmp)
    return csv_path, pq_path
