"""progress.csv across sessions: SB3's CSV writer truncates, so sessions are merged."""

from __future__ import annotations

from pathlib import Path


def merge_csv(parts: list[Path], out: Path, max_steps: int | None = None) -> None:
    """Concatenate CSV files whose headers may differ (union of columns, first seen first).

    With ``max_steps``, rows whose ``time/total_timesteps`` exceeds it are dropped.
    """
    import csv

    rows: list[dict[str, str]] = []
    header: list[str] = []
    for part in parts:
        if not part.is_file():
            continue
        with part.open(newline="") as f:
            reader = csv.DictReader(f)
            header += [k for k in reader.fieldnames or [] if k not in header]
            rows += list(reader)
    if max_steps is not None:
        rows = [r for r in rows if not r.get("time/total_timesteps")
                or int(float(r["time/total_timesteps"])) <= max_steps]
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=header, restval="")
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(out)
