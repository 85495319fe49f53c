"""Property: a mutated shipped file is a clean ConfigError, or it plans and simulates.

The mutations (``config_mutations.py``) start from config/sim.yaml, mower.yaml, hil.yaml,
planner.yaml and the paper scenarios. Each must end in a ConfigError whose text names the
file and is of bounded length, or in a configuration that plans (and, for a few, runs a 5 s
lockstep simulation) without an exception, each stage within a generous time bound
(SIGALRM; a stage past it is a hang). Bounded here (``make test``); the long run is
``bench/bench_config_fuzz.py``.
"""

from __future__ import annotations

import logging

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.unit.config_mutations import mutate, outcome, validating_mutation

COMMON = {
    "deadline": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
}


def _explain(m, o) -> str:
    return f"{o.result} in {o.stage}: {o.detail}\n{m.source.name} {m.ops}\n{m.data[:3000]!r}"


@pytest.fixture(autouse=True)
def _quiet():
    logging.disable(logging.WARNING)
    yield
    logging.disable(logging.NOTSET)


@pytest.mark.timeout(240)
@settings(max_examples=150, **COMMON)
@given(st.randoms(use_true_random=False))
def test_a_mutated_file_is_a_clean_error_or_plans(rnd):
    m = mutate(rnd)
    o = outcome(m, simulate=False)
    assert o.result in ("error", "ok"), _explain(m, o)


@pytest.mark.timeout(240)
@settings(max_examples=3, **COMMON)
@given(st.randoms(use_true_random=False))
def test_a_mutated_file_that_validates_runs_a_5s_simulation(rnd):
    m = validating_mutation(rnd)
    o = outcome(m, simulate=True)
    assert o.result in ("error", "ok"), _explain(m, o)
    assert o.result == "error" or o.simulated
