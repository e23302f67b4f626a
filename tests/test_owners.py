"""RunOwners: the first simulator wins a run; the table and its refusal log stay bounded."""
from l2s.net.owners import LOGGED_MAX, RunOwners


class _Log:
    def __init__(self):
        self.lines = []

    def log(self, event, **fields):
        self.lines.append((event, fields))


def test_the_first_simulator_wins_and_a_release_frees_the_run():
    owners = RunOwners(_Log(), bound=8, event="refused")
    assert owners.claim("r1", "sim0") == "sim0"
    assert owners.claim("r1", "sim1") == "sim0"        # a later claimant does not take it
    assert owners.owner("r1") == "sim0" and "r1" in owners
    owners.release("r1")
    assert owners.owner("r1") is None and "r1" not in owners
    assert owners.claim("r1", "sim1") == "sim1"


def test_the_oldest_unused_run_is_forgotten_first():
    owners = RunOwners(_Log(), bound=3, event="refused")
    for r in ("a", "b", "c"):
        owners.claim(r, "sim0")
    owners.claim("a", "sim0")                           # used again: moves to the back
    owners.claim("d", "sim0")
    assert len(owners) == 3 and "b" not in owners and {"a", "c", "d"} <= {
        r for r in "abcd" if r in owners}


def test_each_refused_pair_is_logged_once_and_the_log_is_bounded():
    log = _Log()
    owners = RunOwners(log, bound=8, event="refused")
    owners.claim("r1", "sim0")
    for _ in range(3):
        owners.refuse("r1", "sim1", "not from the run's simulator")
    assert log.lines == [("refused", {"level": "warning", "run_id": "r1", "sender": "sim1",
                                      "simulator": "sim0",
                                      "reason": "not from the run's simulator"})]
    for i in range(2 * LOGGED_MAX):
        owners.refuse(f"x{i}", "sim1", "flood")
    assert len(log.lines) == LOGGED_MAX
