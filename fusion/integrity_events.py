"""Integrity events: what a detector saw, when, and what the filter did about it.

One record type shared by every detector (GNSS innovation tests, spoofing checks,
jamming, fading vision) so that ``integrity.csv`` and ``metrics.json`` ``integrity`` are
written from a single list. Detectors live beside the source they watch; they only append
:class:`IntegrityEvent` records to an :class:`IntegrityLog`.
"""
from __future__ import annotations

from dataclasses import astuple, dataclass, field

#: Column order of ``integrity.csv``.
INTEGRITY_COLUMNS = ("t_s", "event", "source", "satellite", "statistic", "threshold", "action")


@dataclass(frozen=True)
class IntegrityEvent:
    """One detection, exclusion or recovery.

    t_s : time of the decision (s); event : e.g. ``"spoofing"``, ``"wave_error"``,
    ``"jamming"``, ``"vision_fade"``, ``"recovered"``; source : ``"gnss"``, ``"camera"``,
    ``"radalt"``...; satellite : satellite label (``"G05"``) or ``""`` when the event is not
    about one satellite; statistic, threshold : the test's value and its threshold (NaN
    where none applies); action : what the filter did (``"exclude_gnss"``,
    ``"add_states"``, ``"remove_states"``, ``"report"``, ``"readmit"``...).
    """

    t_s: float
    event: str
    source: str
    satellite: str
    statistic: float
    threshold: float
    action: str

    def row(self) -> tuple:
        return astuple(self)


@dataclass
class IntegrityLog:
    """Time-ordered collection of :class:`IntegrityEvent` records."""

    events: list = field(default_factory=list)

    def add(self, t_s: float, event: str, source: str, statistic: float = float("nan"),
            threshold: float = float("nan"), action: str = "report", satellite: str = "") -> IntegrityEvent:
        e = IntegrityEvent(float(t_s), str(event), str(source), str(satellite), float(statistic),
                           float(threshold), str(action))
        self.events.append(e)
        return e

    def sorted(self) -> list:
        """Events ordered by time (stable for equal times)."""
        return sorted(self.events, key=lambda e: e.t_s)
