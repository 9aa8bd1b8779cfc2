"""Progress of a long computation as lines of text: the fraction done, every 10 %."""

from __future__ import annotations

from collections.abc import Callable


class TenthsProgress:
    """Called with the fraction done (0..1); says ``"<label>: N %"`` each time it passes
    another tenth (once, however many tenths one call passes).

    Parameters
    ----------
    say
        Where the lines go (the commands print them on stderr).
    label
        What is running, the start of each line.
    """

    def __init__(self, say: Callable[[str], None], label: str) -> None:
        self.say = say
        self.label = label
        self.next = 0.1

    def __call__(self, fraction: float) -> None:
        if fraction + 1e-12 >= self.next:
            self.say(f"{self.label}: {100 * min(fraction, 1.0):.0f} %")
            while self.next <= fraction + 1e-12:
                self.next += 0.1
