"""Retrying with exponential backoff, as the worker, its API client and the client's event stream do it.

Each caller builds a `tenacity.Retrying` with its own give-up predicate and log line; the
delays are `exponential`: ``first`` seconds, doubling each retry, at most ``longest``. The
other helpers read a retry's state for the log line and the give-up error.
"""

from __future__ import annotations

import tenacity


def exponential(first: float, longest: float) -> tenacity.wait_exponential:
    """first, 2·first, 4·first, … seconds, never more than ``longest``."""
    return tenacity.wait_exponential(multiplier=first, exp_base=2, max=longest)


def failure(state: tenacity.RetryCallState) -> BaseException:
    """The exception the last attempt raised."""
    assert state.outcome is not None and state.outcome.failed
    exc = state.outcome.exception()
    assert exc is not None
    return exc


def next_sleep(state: tenacity.RetryCallState) -> float:
    """Seconds until the next attempt (in ``before_sleep``)."""
    return state.next_action.sleep if state.next_action is not None else 0.0
