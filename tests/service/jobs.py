"""Scenario specs the service tests submit: real `compression` jobs, sized for the test's purpose."""

from __future__ import annotations

from typing import Any

# Finishes in about a second: a 20 ms ramp, no menisci, few samples.
SMALL: dict[str, Any] = {"ramp_time_s": 0.02, "settle_time_s": 0.0, "menisci": "off", "record_rate_hz": 50.0}
# Runs far longer than any test waits, for cancelling, killing, time limits: 2 × 70 s simulated (10 s settling and
# a 60 s ramp, with and without menisci), ~15 s of wall time even at 6× / 20× real time (a 60 s ramp without menisci
# alone took 3 s and outran a 3 s time limit); 2 samples a second keep its memory small.
LONG: dict[str, Any] = {"ramp_time_s": 60.0, "settle_time_s": 10.0, "menisci": "both", "record_rate_hz": 2.0}
