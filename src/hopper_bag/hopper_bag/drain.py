"""When a recorder may stop (pure; no ROS).

A reliable writer repairs a lost sample only while it lives, and a reader holds back what follows
a gap until the repair comes, in order. A recorder that stops while the control chain's streams
disagree on their newest sample would lose what is still on its way, and the writers stopped
after it cannot have left it behind. So the recorder stops once every stream of the chain that
still has a writer has answered the newest sensor sample (the same stamp), or a time limit
passes (a writer that never answers)."""

from __future__ import annotations


def behind(reference: int | None, newest: dict[str, int | None],
           alive: dict[str, bool]) -> list[str]:
    """The chain streams that have not answered the sample stamped ``reference`` [ns] (the newest
    of the first stream of the chain; None: nothing recorded, nothing to wait for). ``newest``
    gives each other stream's newest stamp (None: none yet), ``alive`` whether it has a writer:
    a stream without one is not waited for. Stamps are compared for equality, not order: a plant
    reset starts its clock at 0 again."""
    if reference is None:
        return []
    return [topic for topic, stamp in newest.items() if alive[topic] and stamp != reference]
