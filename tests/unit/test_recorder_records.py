"""What the recorder writes of a tick, whatever the tick holds."""

from __future__ import annotations

import json
import math

from mower_ctl.frame import Frame
from mower_ctl.recording.recorder import _json, tick_record


def test_a_non_finite_number_is_written_as_null_not_refused():
    out = json.loads(_json({"wanted_mps": [0.5, math.nan], "x": math.inf, "s": "RUNNING"}))
    assert out == {"wanted_mps": [0.5, None], "x": None, "s": "RUNNING"}


def test_a_tick_before_its_stages_ran_records_empty_products():
    rec = tick_record(Frame(t_s=1.25, started_perf_s=0.0))
    assert rec["t_s"] == 1.25 and rec["state"] == "" and rec["reasons"] == []
    assert rec["gated_mps"] == [] and rec["sent_mps"] == [] and rec["pose"] == []
    json.loads(_json(rec))
