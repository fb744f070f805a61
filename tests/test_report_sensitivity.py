"""A sensitivity flip is a change of reading beyond the noise of rerunning the default protocol
(swimbench.reports.sensitivity.flips, noise)."""

from swimbench.reports.sensitivity import Protocol, flips, noise, within_noise
from swimbench.reports.verdicts import Verdict


def _protocol(name: str, probabilities: dict[str, float]) -> Protocol:
    verdicts = {"1": Verdict("c", "not reproduced", problems=probabilities, key="1")}
    return Protocol(name, name, None, [], verdicts)


def test_a_flip_is_a_reversal_beyond_the_noise_of_the_default_rerun():
    reference = _protocol("paper", {"low-distance": 0.95, "high-energy": 0.05}).verdicts
    default = _protocol("default", {"low-distance": 0.95, "high-energy": 0.0})
    yardstick = noise(default, reference)
    assert yardstick == {("1", "low-distance"): 0.0, ("1", "high-energy"): 0.05}
    # holds -> fails at low-distance, far beyond the rerun's agreement: a flip
    reversed_ = _protocol("reversed", {"low-distance": 0.05, "high-energy": 0.0})
    assert flips(default, reversed_, yardstick) == ["1"]
    # holds -> undecided is a move, not a flip
    weaker = _protocol("weaker", {"low-distance": 0.6, "high-energy": 0.0})
    assert flips(default, weaker, yardstick) == []
    assert within_noise(default, weaker, yardstick) == {"1": ["low-distance"]}
    # a reversal no larger than the noise of rerunning the default protocol is no flip
    noisy = _protocol("paper", {"low-distance": 0.95, "high-energy": 0.95}).verdicts
    wide = noise(_protocol("default", {"low-distance": 0.95, "high-energy": 0.02}), noisy)
    assert flips(_protocol("default", {"low-distance": 0.95, "high-energy": 0.02}),
                 _protocol("up", {"low-distance": 0.95, "high-energy": 0.92}), wide) == []
    # a move that keeps the reading is nothing, however large; without a reference every
    # reversal counts
    assert flips(default, _protocol("same", {"low-distance": 0.9, "high-energy": 0.1}),
                 yardstick) == []
    assert flips(default, reversed_) == ["1"]
