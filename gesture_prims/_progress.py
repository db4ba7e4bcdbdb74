"""How much of a long command is finished: the count its Ctrl-C line gives.

A command (`gesture_prims._reprocess.reprocess`,
`gesture_prims.recognition._experiment.run_recognition`) updates a `Progress` as it
finishes its units of work; the command line reads it when the command is interrupted
("interrupted; 2 of 3 folds done, rerun to resume"). Counting only: no numerics, no
output here."""

from dataclasses import dataclass


@dataclass
class Progress:
    """`done` of `total` `unit` finished.

    - `unit`: what is counted, plural: ``"variants"``, ``"inputs"``, ``"folds"``.
    - `total`: how many the command has to do; None until it knows (the inputs not yet
      found, the folds not yet made).
    - `done`: how many are finished and kept (a rerun does not do them again).
    - `kept`: where the finished ones are kept, for the message (e.g. ``"runs/x/"``).
    - `bar`: the command draws a status bar on stderr (``\r`` and no newline, as
      `reprocess` does), so a message there starts with ``\r``.
    """

    unit: str
    total: int | None = None
    done: int = 0
    kept: str = ""
    bar: bool = False

    def summary(self) -> str:
        """``"2 of 6 variants done (kept in runs/x/)"``; ``"0 variants done"`` while
        `total` is unknown."""
        count = (
            f"{self.done} {self.unit}"
            if self.total is None
            else f"{self.done} of {self.total} {self.unit}"
        )
        where = f" (kept in {self.kept})" if self.kept and self.done else ""
        return f"{count} done{where}"
