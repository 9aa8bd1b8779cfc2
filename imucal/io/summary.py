"""What ``imucal info`` prints about a log: channels, size, timing, gaps, ranges, clipping."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from imucal.io.logs import FloatArray, ImuLog
from imucal.io.validation import Gap, Sampling, Saturation, find_gaps, find_saturation, sampling


@dataclass(frozen=True)
class ChannelStats:
    """Range of one channel.

    Attributes
    ----------
    name
        ``gyro x`` ... ``accel z``, ``temperature``.
    unit
        ``rad/s``, ``m/s^2``, ``counts`` or ``degC``.
    minimum, maximum, mean, std
        In ``unit``.
    """

    name: str
    unit: str
    minimum: float
    maximum: float
    mean: float
    std: float


@dataclass(frozen=True)
class LogSummary:
    """Summary of one log.

    Attributes
    ----------
    unit
        Unit name.
    source
        File it was read from.
    n_samples
        Rows N.
    start_ns, end_ns
        First and last timestamp, int64 ns.
    duration_s
        ``end - start``, s.
    sampling
        Rate and jitter, or ``None`` with fewer than two samples.
    gaps
        Gaps found with ``max_interval_factor``.
    gap_lines
        Line (text logs) of the sample after each gap, ``None`` where not known.
    channels
        Per-channel ranges, gyro first.
    saturation
        ``"gyro"`` / ``"accel"`` -> :class:`Saturation`.
    notes
        The log's notes (conversions, allowed gaps, bag topic).
    """

    unit: str
    source: Path | None
    n_samples: int
    start_ns: int
    end_ns: int
    duration_s: float
    sampling: Sampling | None
    gaps: list[Gap]
    gap_lines: list[int | None]
    channels: list[ChannelStats]
    saturation: dict[str, Saturation]
    accel_unit: str
    gyro_unit: str | None
    has_temperature: bool
    notes: tuple[str, ...] = field(default=())


def _stats(name: str, unit: str, values: FloatArray) -> ChannelStats:
    return ChannelStats(
        name=name,
        unit=unit,
        minimum=float(values.min()),
        maximum=float(values.max()),
        mean=float(values.mean()),
        std=float(values.std()),
    )


def summarize(
    log: ImuLog,
    *,
    max_interval_factor: float = 1.5,
    gap_lines: list[int | None] | None = None,
    accel_full_scale: float | None = None,
    gyro_full_scale: float | None = None,
) -> LogSummary:
    """Summarise ``log`` (see :class:`LogSummary`).

    Parameters
    ----------
    max_interval_factor
        Gap threshold in median intervals (as in :func:`find_gaps`).
    gap_lines
        Lines of the samples after the gaps, if the reader knows them.
    accel_full_scale, gyro_full_scale
        Sensor ranges in the log's units (m/s² or counts, rad/s or counts), if known;
        otherwise saturation is judged from flat runs at the extremes.
    """
    gaps = find_gaps(log.t_ns, max_interval_factor=max_interval_factor)
    lines = gap_lines if gap_lines is not None and len(gap_lines) == len(gaps) else None
    channels: list[ChannelStats] = []
    saturation: dict[str, Saturation] = {}
    if log.gyro is not None:
        for axis, name in enumerate("xyz"):
            channels.append(_stats(f"gyro {name}", log.gyro_unit, log.gyro[:, axis]))
        saturation["gyro"] = find_saturation(log.gyro, full_scale=gyro_full_scale)
    for axis, name in enumerate("xyz"):
        channels.append(_stats(f"accel {name}", log.accel_unit, log.accel[:, axis]))
    saturation["accel"] = find_saturation(log.accel, full_scale=accel_full_scale)
    if log.temperature is not None:
        channels.append(_stats("temperature", "degC", log.temperature))
    return LogSummary(
        unit=log.unit,
        source=log.source,
        n_samples=log.n_samples,
        start_ns=int(log.t_ns[0]),
        end_ns=int(log.t_ns[-1]),
        duration_s=log.duration_s,
        sampling=(
            sampling(log.t_ns, max_interval_factor=max_interval_factor)
            if log.n_samples > 1
            else None
        ),
        gaps=gaps,
        gap_lines=lines if lines is not None else [None] * len(gaps),
        channels=channels,
        saturation=saturation,
        accel_unit=log.accel_unit,
        gyro_unit=log.gyro_unit if log.gyro is not None else None,
        has_temperature=log.temperature is not None,
        notes=log.notes,
    )


def _clock(seconds: float) -> str:
    whole = int(seconds)
    h, rest = divmod(whole, 3600)
    m, s = divmod(rest, 60)
    return f"{h:d}:{m:02d}:{s + seconds - whole:06.3f}"


def _interval(seconds: float) -> str:
    if seconds == 0:
        return "0 s"
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "µs"), (1e-9, "ns")):
        if abs(seconds) >= scale:
            return f"{seconds / scale:.4g} {unit}"
    return f"{seconds / 1e-9:.3g} ns"


def format_summary(summary: LogSummary, *, max_gaps: int = 10) -> str:
    """Human-readable text of a :class:`LogSummary` (several lines, no trailing newline)."""
    out: list[str] = []
    title = str(summary.source) if summary.source is not None else summary.unit
    out.append(title)
    channels = []
    if summary.gyro_unit is not None:
        channels.append(f"gyroscope x,y,z [{summary.gyro_unit}]")
    channels.append(f"accelerometer x,y,z [{summary.accel_unit}]")
    if summary.has_temperature:
        channels.append("temperature [degC]")
    rows = [
        ("unit", summary.unit),
        ("channels", "; ".join(channels)),
        ("samples", f"{summary.n_samples:,}".replace(",", " ")),
        ("duration", f"{summary.duration_s:.3f} s ({_clock(summary.duration_s)})"),
        ("time span", f"{summary.start_ns} .. {summary.end_ns} ns"),
    ]
    s = summary.sampling
    if s is not None:
        rows.append(
            ("rate", f"{s.rate_hz:.6g} Hz (median interval {_interval(s.median_interval_s)})")
        )
        rows.append(
            (
                "jitter",
                f"rms {_interval(s.jitter_rms_s)}, max {_interval(s.jitter_max_s)}; "
                f"intervals {_interval(s.min_interval_s)} .. {_interval(s.max_interval_s)}",
            )
        )
    if summary.gaps:
        total = sum(g.duration_s for g in summary.gaps)
        rows.append(("gaps", f"{len(summary.gaps)}, {total:.6g} s in all"))
    else:
        rows.append(("gaps", "none"))
    width = max(len(k) for k, _ in rows)
    out += [f"  {k:<{width}}  {v}" for k, v in rows]
    for gap, line in list(zip(summary.gaps, summary.gap_lines, strict=True))[:max_gaps]:
        where = f"line {line}" if line is not None else f"sample {gap.index + 2}"
        offset = (gap.start_ns - summary.start_ns) * 1e-9
        out.append(
            f"    gap of {gap.duration_s:.6g} s at t = {offset:.6g} s "
            f"({gap.start_ns} -> {gap.end_ns} ns, before {where})"
        )
    if len(summary.gaps) > max_gaps:
        out.append(f"    ... and {len(summary.gaps) - max_gaps} more")
    out.append(
        "  channel        unit          min          max         mean          std  saturated"
    )
    for ch in summary.channels:
        sensor = ch.name.split()[0]
        sat_text = "-"
        sat = summary.saturation.get(sensor)
        if sat is not None and ch.name != "temperature":
            axis = "xyz".index(ch.name.split()[1])
            if sat.count[axis]:
                sat_text = f"{100 * sat.fraction[axis]:.3g} % ({int(sat.count[axis])})"
        out.append(
            f"  {ch.name:<13}  {ch.unit:<6} {ch.minimum:>12.6g} {ch.maximum:>12.6g} "
            f"{ch.mean:>12.6g} {ch.std:>12.6g}  {sat_text}"
        )
    for sensor, sat in summary.saturation.items():
        if sat.any and sat.first_index is not None:
            out.append(f"  {sensor} saturates first at sample {sat.first_index + 1}")
    for note in summary.notes:
        out.append(f"  note: {note}")
    return "\n".join(out)
