"""Write a simulated dataset: FASTRAK recordings in the recorder's own format, plus truth.

Layout of ``OUT``::

    recordings/<subject>/      raw.bin, chunks.txt, meta.json (as `Recorder` writes them)
    truth/<subject>.npz        times (T,) s, angles (T, 4) deg, segments (M, 3)
                               [gesture, start, stop) frames, gesture_names, body
    manifest.csv               subject, gesture, repetition, source, start, stop

The byte stream is what the unit would send in ASCII with output list 2,4,1:
per frame one record per station in station order. The host reads each frame in
one to three chunks a few milliseconds after the frame time, as a serial port
delivers them.
"""

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._errors import InputError
from .._files import write_bytes_atomic
from ..ingest import attitude_angles
from ..ingest._parser import encode_frames
from ..ingest._recording import RecordingWriter, recording_meta
from ._gestures import GESTURE_NAMES
from ._performer import Session, make_subjects, perform
from ._sensors import STATIONS, sensor_stream

START_UNIX = 1_767_225_600.0  # 2026-01-01T00:00:00Z: simulated recordings are reproducible
STATUS_RECORD = "21S3F7    F3F    4.05gesture-prims simulated FASTRAK      "


@dataclass(frozen=True)
class SimulatedDataset:
    """What `simulate_dataset` wrote: the folder, the subjects' sessions (with truth) and
    the recording folder of each subject."""

    out: Path
    sessions: list[Session]
    recordings: list[Path]


def frame_bytes(positions: np.ndarray, rotations: np.ndarray) -> list[bytes]:
    """ASCII records (items 2,4,1) of every frame: `positions` `(T, 4, 3)` cm and
    `rotations` `(T, 4, 3, 3)` -> one bytes object per frame (four records)."""
    return encode_frames(STATIONS, positions, attitude_angles(rotations))


def write_recording(
    out: Path,
    times: np.ndarray,
    frames: list[bytes],
    rng: np.random.Generator,
    port: str = "simulated",
) -> None:
    """Write frames sent at `times` (seconds) as a recording, in 1-3 reads per frame
    arriving 2-8 ms after the frame time, 1 ms apart."""
    meta = recording_meta(
        port=port,
        baud=115200,
        stations=STATIONS,
        items=(2, 4, 1),
        units="cm",
        format="ascii",
        status_record=STATUS_RECORD,
        start_unix=START_UNIX,
    )
    size = np.array([len(f) for f in frames], np.int64)
    if np.any(size < 3):
        raise InputError("frames: expected frames of at least 3 bytes")
    n = size.shape[0]
    # 0, 1 or 2 cuts per frame at distinct places inside it
    n_cuts = rng.integers(0, 3, n)
    first = rng.integers(1, size)
    second = rng.integers(1, size - 1)
    second += second >= first
    lo, hi = np.minimum(first, second), np.maximum(first, second)
    cut1 = np.select([n_cuts == 0, n_cuts == 1], [size, first], lo)
    cut2 = np.where(n_cuts == 2, hi, size)
    bounds = np.stack([np.zeros(n, np.int64), cut1, cut2, size], axis=1)
    pieces = np.diff(bounds, axis=1)  # (n, 3) read sizes, 0 past the last read
    arrival = np.asarray(times, float) + rng.uniform(0.002, 0.008, n)
    read_times = arrival[:, None] + 0.001 * np.arange(3)[None, :]
    keep = pieces > 0
    writer = RecordingWriter(out, meta)
    try:
        writer.append_many(read_times[keep], pieces[keep], b"".join(frames))
    finally:
        writer.close()
    writer.close(
        {
            "complete": True,
            "stop_reason": "duration",
            "error": None,
            "duration_s": float(times[-1] + 0.01),
            "n_bytes": writer.n_bytes,
            "n_chunks": writer.n_chunks,
            "n_records": 4 * len(frames),
            "watchdog_fires": 0,
            "simulated": True,
        }
    )


def simulate_dataset(
    out: str | os.PathLike,
    subjects: int = 3,
    reps: int = 10,
    seed: int = 0,
    rate: float = 25.0,
) -> SimulatedDataset:
    """Simulate `subjects` people performing each of the eight gestures `reps` times at
    `rate` Hz, and write recordings and truth to `out` (layout in the module docstring).
    Deterministic for a given seed. Refuses a folder that already holds recordings."""
    if subjects < 1 or reps < 1:
        raise InputError(f"subjects, reps: expected positive counts, got {subjects}, {reps}")
    if not 10 <= rate <= 120:
        raise InputError(f"rate: expected a frame rate of 10..120 Hz, got {rate}")
    out = Path(out)
    rng = np.random.default_rng(seed)
    people = make_subjects(subjects, rng)
    sessions, recordings = [], []
    manifest = io.StringIO()
    table = csv.writer(manifest, lineterminator="\n")
    table.writerow(["subject", "gesture", "repetition", "source", "start", "stop"])
    for person in people:
        session = perform(person, list(range(len(GESTURE_NAMES))), reps, rng, rate=rate)
        stream = sensor_stream(session, rng)
        rec = out / "recordings" / person.name
        write_recording(rec, session.times, frame_bytes(stream.positions, stream.rotations), rng)
        buf = io.BytesIO()
        np.savez(
            buf,
            times=session.times,
            angles=session.angles,
            segments=session.segments,
            gesture_names=np.array(GESTURE_NAMES),
            upper_len=person.upper_len,
            fore_len=person.fore_len,
            rate=rate,
        )
        write_bytes_atomic(out / "truth" / f"{person.name}.npz", buf.getvalue())
        counts: dict[int, int] = {}
        for g, start, stop in session.segments:
            counts[g] = counts.get(g, 0) + 1
            table.writerow(
                [person.name, GESTURE_NAMES[g], counts[g], f"recordings/{person.name}", start, stop]
            )
        sessions.append(session)
        recordings.append(rec)
    write_bytes_atomic(out / "manifest.csv", manifest.getvalue().encode())
    return SimulatedDataset(out, sessions, recordings)
