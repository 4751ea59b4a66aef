"""The fates of one receiver's share links in process (agents/board.py).

Each link into a receiver has its own generator (protocol/faults.py), and each message on it
draws what `_Link.lost` and `_Link.delay` draw, in order. Most links of a sweep draw nothing but
uniforms (`Generator.random`): Bernoulli loss with a fixed delay, or Gilbert-Elliott bursts with
a fixed delay. A block of k uniforms, `random(k)`, is the same k numbers as k calls one at a
time (a call costs ~0.7 µs, as much as the rest of a share's fate), so those links draw in blocks
of `BLOCK`: the same draws, the same losses and the same due times as one at a time. Only the
generators' own state runs ahead of the draws taken (`taken` counts them; tests/test_board.py
advances a fresh generator by as many). Other links (jitter, reordering) keep their generator's
own calls.
"""

from __future__ import annotations

from hocbf_swarm.protocol.faults import FaultInjector

BLOCK = 64  # uniforms drawn at a time per link; even, so a two-draw (burst) message never straddles two blocks

OTHER, CLEAN, BERNOULLI, BURSTS = 0, 1, 2, 3  # a link's kind


class ShareFates:
    """One receiver's share links, and the uniforms its block-drawing links have drawn."""

    def __init__(self, injector: FaultInjector, n_robots: int) -> None:
        self.injector = injector
        self.links: dict[int, object] = {}  # sender -> the injector's link
        self.clean: set[int] = set()  # the senders whose links are clean
        self.kind = [OTHER] * n_robots
        self.draws = [0] * n_robots  # uniforms a message takes: 0, 1 or 2
        self.loss = [0.0] * n_robots  # Bernoulli's
        self.fixed_delay = [0.0] * n_robots  # a block-drawing link's
        self.ge = [(0.0, 0.0, 0.0, 0.0)] * n_robots  # Gilbert-Elliott's p, r, 1 - h, 1 - k
        self.bad = [False] * n_robots  # its chain's state
        self.blocks: list[list[float]] = [[] for _ in range(n_robots)]
        self.at = [BLOCK] * n_robots  # the next uniform of each block
        self.taken = [0] * n_robots  # uniforms taken, per link

    def link(self, sender: int):
        """The link from `sender` (made on first use, its kind noted)."""
        link = self.links.get(sender)
        if link is not None:
            return link
        link = self.links[sender] = self.injector.link("share", sender)
        f = link.faults
        fixed = f.jitter_s == 0 and f.reorder == 0 and f.duplicate == 0 and f.corrupt == 0
        if link.clean:
            self.kind[sender] = CLEAN
            self.clean.add(sender)
        elif fixed and f.loss_model == "bernoulli":
            self.kind[sender], self.loss[sender], self.draws[sender] = BERNOULLI, f.loss, 1 if f.loss > 0 else 0
        elif fixed:  # gilbert_elliott: the chain moves, then the state's loss (`_Link.lost`)
            self.kind[sender], self.draws[sender] = BURSTS, 2
            self.ge[sender] = (f.ge_p, f.ge_r, f.ge_1_h, f.ge_1_k)
        self.fixed_delay[sender] = max(0.0, f.delay_s + 0.0)  # `_Link.delay` without jitter or reordering
        return link

    def lost(self, sender: int) -> bool:
        """`_Link.lost` of the next message from `sender`, its uniforms from the block."""
        kind = self.kind[sender]
        if kind == OTHER:
            return self.links[sender].lost()
        draws = self.draws[sender]
        if not draws:
            return False
        at = self.at[sender]
        if at + draws > BLOCK:  # with an even block and one or two a message: the block is used up
            block = self.blocks[sender] = self.links[sender].rng.random(BLOCK).tolist()
            at = 0
        else:
            block = self.blocks[sender]
        self.at[sender] = at + draws
        self.taken[sender] += draws
        if kind == BERNOULLI:
            return block[at] < self.loss[sender]
        p, r, lost_bad, lost_good = self.ge[sender]
        bad = self.bad[sender] = not (block[at] < r) if self.bad[sender] else block[at] < p
        return block[at + 1] < (lost_bad if bad else lost_good)

    def delay(self, sender: int) -> float:
        """`_Link.delay` of the next message from `sender` that was not lost."""
        if self.kind[sender] == OTHER:
            return self.links[sender].delay()
        return self.fixed_delay[sender]
