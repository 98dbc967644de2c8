#!/usr/bin/env python3
"""Reference TD3 of the project in PyTorch: the straightforward port a Python user would write.

scripts/bench_td3.sh runs it next to the Rust TD3 (agents/td3) and reports the ratio of their
gradient updates per second on one core; --mode sweep reproduces the Rust trainer's seeds x grids
study (agents/td3/src/sweep.rs) so its first-attempt success rate can be reported next to ours.

The algorithm is TD3 as published by its authors (Fujimoto et al. 2018, github.com/sfujim/TD3,
TD3.py / utils.py / main.py) with its default hyper-parameters:
  twin critics Q1, Q2 and a deterministic tanh actor, each with its own target copy;
  critic target y = r + not_done * discount * min(Q1', Q2')(s', a'), with target policy smoothing
  a' = clip(actor'(s') + clip(N(0, policy_noise), -noise_clip, noise_clip), -1, 1);
  loss MSE(Q1, y) + MSE(Q2, y); actor loss -Q1(s, actor(s)) and Polyak target updates every
  policy_freq-th critic step;
  discount 0.99, tau 0.005, policy_noise 0.2, noise_clip 0.5, policy_freq 2, Adam lr 3e-4 for the
  actor and the critics, batch 256, replay buffer of 1e6 sampled uniformly with replacement,
  Gaussian exploration noise of std 0.1 on the actor's output.
The one change is the size of the networks: the paper's (Phang & Hirata) hidden layers 16 and 8
instead of 256 and 256, for the actor and for each critic. That is --preset sfujim, the default.
--preset copilot takes the values of config/td3.toml's [td3] table as shipped instead (discount
0.5, Adam 1e-3, critics that see softmax(proto / 0.1), 20% uniformly random proto-actions, no
time limit, the state in cells from the centre); every flag overrides its preset's value.

The environment is the project's 16x16 grid (the rules of agents/env/src/grid.rs): the player
spawns at (8, 8), one visible target on a random free cell; moves left, right, up (y - 1), down
(y + 1); reward +1 for reaching the visible target (which then moves to a new free cell), +0.5 for
a move that brings the player closer to it, -0.5 for a move away, -10 for a move across the
boundary (a fail: terminal for TD3, the episode restarts at the spawn cell with a new target).
--env invisible adds the invisible target: while there is none, one appears on a random free cell
with probability 0.01 per step (not on the step that collected the last one); reaching it gives
+10. TD3 observes (player x, player y, target x, target y), scaled by --state (unit: / 15), never
the invisible target.

The actor's output becomes a move by --mapping:
  argmax4  4-D proto-action, one entry per move (left, right, up, down); the move is its argmax.
           The replay buffer stores the (noisy) proto-action, so the critics learn Q(s, proto)
           (or Q(s, softmax(proto / T)) with --critic-action softmax).
  dir2     2-D (ax, ay); scores (-ax, ax, -ay, ay), the move is their argmax.

Modes (the last line printed is always one JSON object):
  bench  fill the buffer with 10 000 uniformly random transitions, do 200 warm-up updates, then
         time --updates gradient updates (each one critic step; every 2nd also the actor step and
         the target updates). Keys: updates, seconds, updates_per_s, torch, ...
  loop   --start uniformly random steps, then --steps timed steps of actor + exploration noise,
         environment step and one update each. Keys: env_steps, seconds, steps_per_s, ...
  learn  as loop, then a greedy evaluation of --eval-steps steps in each variant: visible and
         invisible targets reached, fails, closer moves, reward, and the shortest-path oracle's
         targets in the same world for scale.
  sweep  master seeds 1..--seeds on --env visible|invisible|both: one TD3 per (grid, seed), first
         attempt only, trained as the Rust trainer trains one (attempt_td3 and its Validator:
         validation, confirmation worlds, early stop, best weights), then evaluated greedily on
         20 fixed worlds x 1000 steps against the oracle. The seeds train together as one batch of
         independent networks (SeedBatch). One JSON line per seed as it finishes, then the summary.
  selftest  checks the sweep's training: a batch of seeds trains each seed bit for bit as it
         trains alone, the stacked update equals the TD3 class below, and the actor's gradient
         through the softmax is td3.rs's. Exit status 1 when a check fails.

Run on one thread for the benchmark: OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 ... --threads 1.
Pinned versions: scripts/requirements-td3.txt.
"""
import argparse
import copy
import csv
import json
import math
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

# --------------------------------------------------------------------------- presets
# The hyper-parameters a preset sets; an explicit flag overrides its value. The validation and
# evaluation keys (--val-worlds, --confirm-factor, --eval-worlds, ...) are the Rust trainer's in
# both presets; --early-stop-ratio is the shipped 0.99 in copilot, the earlier 0.97 in sfujim.
PRESETS = {
    # The authors' defaults: what bench, loop and learn have always run.
    "sfujim": dict(discount=0.99, actor_lr=3e-4, critic_lr=3e-4, critic_action="proto",
                   critic_temperature=0.1, actor_gradient="exact", random_action_prob=0.0,
                   state="unit", warmup=10_000, total_steps=60_000, max_ep=1000,
                   eval_every=2500, batch=256, expl=0.1, tau=0.005, policy_noise=0.2,
                   noise_clip=0.5, policy_freq=2, h1=16, h2=8, early_stop_ratio=0.97),
    # config/td3.toml [td3] as shipped (Td3Config::default in agents/td3/src/config.rs);
    # --state unit --early-stop-ratio 0.97 gives the configuration before docs/TD3.md's change 6.
    "copilot": dict(discount=0.5, actor_lr=1e-3, critic_lr=1e-3, critic_action="softmax",
                    critic_temperature=0.1, actor_gradient="exact", random_action_prob=0.2,
                    state="cells", warmup=10_000, total_steps=60_000, max_ep=0,
                    eval_every=2500, batch=256, expl=0.1, tau=0.005, policy_noise=0.2,
                    noise_clip=0.5, policy_freq=2, h1=16, h2=8, early_stop_ratio=0.99),
}

# --------------------------------------------------------------------------- environment
# (dx, dy) per move, in the project's order: left, right, up, down (up decreases y).
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


def encode_state(coords, state, size=16):
    """The networks' view of (player x, y, target x, y): StateEncoding of config.rs."""
    c = np.asarray(coords, dtype=np.float32)
    if state == "unit":
        return c / np.float32(size - 1)
    half = np.float32((size - 1) / 2)
    return (c - half) / half if state == "centered" else c - half


class Grid:
    """The project's grid world; all its randomness comes from its own generator."""

    def __init__(self, invisible=False, size=16, p_invisible=0.01, seed=0, state="unit"):
        self.size = size
        self.with_invisible = invisible
        self.p_invisible = p_invisible
        self.state = state
        self.rng = np.random.default_rng(seed)
        self.spawn = (size // 2, size // 2)
        self.player = self.spawn
        self.target = None
        self.hidden = None  # the invisible target's cell, when there is one
        self.restart()

    def _free_cell(self):
        while True:
            c = (int(self.rng.integers(self.size)), int(self.rng.integers(self.size)))
            if c != self.player and c != self.target and c != self.hidden:
                return c

    def restart(self):
        """New episode: player at the spawn cell, a new visible target, no invisible one."""
        self.player = self.spawn
        self.target = None
        self.hidden = None
        self.target = self._free_cell()

    def observe(self):
        return encode_state(self.player + self.target, self.state, self.size)

    def step(self, move):
        """Apply move 0..3; returns (reward, fail, event dict)."""
        ev = {"visible": 0, "invisible": 0, "fail": 0, "closer": 0}
        dx, dy = MOVES[move]
        nx, ny = self.player[0] + dx, self.player[1] + dy
        if not (0 <= nx < self.size and 0 <= ny < self.size):
            ev["fail"] = 1
            self.restart()
            return -10.0, True, ev
        tx, ty = self.target
        before = abs(self.player[0] - tx) + abs(self.player[1] - ty)
        after = abs(nx - tx) + abs(ny - ty)
        self.player = (nx, ny)
        reward = 0.0
        if self.player == self.hidden:
            ev["invisible"] = 1
            reward += 10.0
            self.hidden = None
        if self.player == self.target:
            ev["visible"] = 1
            ev["closer"] = 1
            reward += 1.0
            self.target = self._free_cell()
        elif after < before:
            ev["closer"] = 1
            reward += 0.5
        elif after > before:
            reward -= 0.5
        if (self.with_invisible and self.hidden is None and not ev["invisible"]
                and self.rng.random() < self.p_invisible):
            self.hidden = self._free_cell()
        return reward, False, ev

    def oracle_move(self):
        """Shortest-path move towards the visible target (x first, then y)."""
        dx = self.target[0] - self.player[0]
        dy = self.target[1] - self.player[1]
        if dx != 0:
            return 1 if dx > 0 else 0
        return 3 if dy > 0 else 2


def to_move(mapping, a):
    scores = a if mapping == "argmax4" else np.array([-a[0], a[0], -a[1], a[1]])
    return int(np.argmax(scores))  # first entry on ties


# --------------------------------------------------------------------------- replay buffer
class Replay:
    """Ring buffer of (s, a, s', r, not_done), sampled uniformly with replacement."""

    def __init__(self, s_dim, a_dim, capacity=1_000_000):
        self.capacity = capacity
        self.next = 0
        self.size = 0
        self.s = np.zeros((capacity, s_dim), dtype=np.float32)
        self.a = np.zeros((capacity, a_dim), dtype=np.float32)
        self.s2 = np.zeros((capacity, s_dim), dtype=np.float32)
        self.r = np.zeros((capacity, 1), dtype=np.float32)
        self.not_done = np.zeros((capacity, 1), dtype=np.float32)

    def push(self, s, a, s2, r, done):
        i = self.next
        self.s[i] = s
        self.a[i] = a
        self.s2[i] = s2
        self.r[i] = r
        self.not_done[i] = 0.0 if done else 1.0
        self.next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n):
        idx = np.random.randint(0, self.size, size=n)
        return tuple(torch.from_numpy(arr[idx])
                     for arr in (self.s, self.a, self.s2, self.r, self.not_done))


# --------------------------------------------------------------------------- critic input
def softmax_t(p, temperature, dim=-1):
    """softmax(p / T) over the moves (axis dim). Written out because torch.softmax over 4
    entries is several times slower here; the max is detached as the softmax does not depend on
    it."""
    e = torch.exp((p - p.amax(dim, keepdim=True).detach()) / temperature)
    return e / e.sum(dim, keepdim=True)


def straight_through(p, temperature, dim=-1):
    """softmax(p / T) forward; backward the identity centred over the moves (ActorGradient::
    StraightThrough): dQ/dp_k = dQ/ds_k - mean_i dQ/ds_i."""
    c = p - p.mean(dim, keepdim=True)
    return softmax_t(p.detach(), temperature, dim) + (c - c.detach())


def critic_views(cfg, dim=-1):
    """(what the critics see of a stored or target action, what they see of the actor's output
    in the actor loss): CriticAction and ActorGradient of config.rs; the moves along axis dim."""
    if cfg.critic_action == "proto":
        ident = lambda a: a  # noqa: E731
        return ident, ident
    t = cfg.critic_temperature
    stored = lambda a: softmax_t(a, t, dim)  # noqa: E731
    if cfg.actor_gradient == "exact":
        return stored, stored
    return stored, lambda a: straight_through(a, t, dim)


# --------------------------------------------------------------------------- networks
class Actor(nn.Module):
    def __init__(self, s_dim, a_dim, h1, h2):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(s_dim, h1), nn.ReLU(),
                                  nn.Linear(h1, h2), nn.ReLU(),
                                  nn.Linear(h2, a_dim), nn.Tanh())

    def forward(self, s):
        return self.body(s)


def q_head(in_dim, h1, h2):
    return nn.Sequential(nn.Linear(in_dim, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(),
                         nn.Linear(h2, 1))


class TwinCritic(nn.Module):
    def __init__(self, s_dim, a_dim, h1, h2):
        super().__init__()
        self.q1 = q_head(s_dim + a_dim, h1, h2)
        self.q2 = q_head(s_dim + a_dim, h1, h2)

    def forward(self, s, a):
        sa = torch.cat((s, a), dim=1)
        return self.q1(sa), self.q2(sa)

    def first(self, s, a):
        return self.q1(torch.cat((s, a), dim=1))


# --------------------------------------------------------------------------- TD3
class TD3:
    def __init__(self, s_dim, a_dim, h1=16, h2=8, lr=3e-4, discount=0.99, tau=0.005,
                 policy_noise=0.2, noise_clip=0.5, policy_freq=2, critic_lr=None,
                 views=(None, None)):
        """lr is the actor's (and the critics' unless critic_lr is given); views are
        critic_views(): what the critics see of an action (None: the action itself)."""
        self.actor = Actor(s_dim, a_dim, h1, h2)
        self.actor_target = copy.deepcopy(self.actor)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critic = TwinCritic(s_dim, a_dim, h1, h2)
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(),
                                           lr=lr if critic_lr is None else critic_lr)
        self.discount = discount
        self.tau = tau
        self.policy_noise = policy_noise
        self.noise_clip = noise_clip
        self.policy_freq = policy_freq
        ident = lambda a: a  # noqa: E731
        self.view, self.actor_view = (v or ident for v in views)
        self.iterations = 0

    @torch.no_grad()
    def act(self, s):
        return self.actor(torch.from_numpy(s).unsqueeze(0))[0].numpy()

    def _soft_update(self, net, target):
        with torch.no_grad():
            for p, tp in zip(net.parameters(), target.parameters()):
                tp.mul_(1.0 - self.tau).add_(p, alpha=self.tau)

    def update(self, buf, batch):
        """One gradient update: a critic step, and every policy_freq-th an actor step."""
        s, a, s2, r, not_done = buf.sample(batch)
        self.learn(s, a, s2, r, not_done, torch.randn_like(a))

    def learn(self, s, a, s2, r, not_done, noise):
        """update() on a given batch; noise is the standard normal draw of the smoothing."""
        self.iterations += 1
        with torch.no_grad():
            smooth = (noise * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
            a2 = (self.actor_target(s2) + smooth).clamp(-1.0, 1.0)
            t1, t2 = self.critic_target(s2, self.view(a2))
            y = r + not_done * self.discount * torch.min(t1, t2)
        q1, q2 = self.critic(s, self.view(a))
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        if self.iterations % self.policy_freq == 0:
            actor_loss = -self.critic.first(s, self.actor_view(self.actor(s))).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            self._soft_update(self.critic, self.critic_target)
            self._soft_update(self.actor, self.actor_target)


# --------------------------------------------------------------------------- runs
def random_steps(env, buf, a_dim, mapping, n, max_ep):
    """n transitions of uniformly random proto-actions in [-1, 1]."""
    s, ep_len = env.observe(), 0
    for _ in range(n):
        a = np.random.uniform(-1.0, 1.0, size=a_dim).astype(np.float32)
        r, fail, _ = env.step(to_move(mapping, a))
        s2 = env.observe()
        buf.push(s, a, s2, r, fail)
        s, ep_len = s2, 0 if fail else ep_len + 1
        if max_ep and ep_len >= max_ep:  # time limit: the stored transition still bootstraps
            env.restart()
            s, ep_len = env.observe(), 0


def train_steps(agent, env, buf, args, a_dim):
    """args.steps steps of noisy actor + environment step + one update; returns counters."""
    tally = {"train_fails": 0, "train_visible": 0, "train_invisible": 0, "episodes": 0}
    s, ep_len = env.observe(), 0
    for _ in range(args.steps):
        # The draw only when asked for, so the default keeps the stream it always had.
        if args.random_action_prob > 0 and np.random.random() < args.random_action_prob:
            a = np.random.uniform(-1.0, 1.0, size=a_dim).astype(np.float32)
        else:
            a = agent.act(s) + np.random.normal(0.0, args.expl, size=a_dim)
            a = np.clip(a, -1.0, 1.0).astype(np.float32)
        r, fail, ev = env.step(to_move(args.mapping, a))
        s2 = env.observe()
        buf.push(s, a, s2, r, fail)
        agent.update(buf, args.batch)
        tally["train_fails"] += ev["fail"]
        tally["train_visible"] += ev["visible"]
        tally["train_invisible"] += ev["invisible"]
        s, ep_len = s2, ep_len + 1
        if fail or (args.max_ep and ep_len >= args.max_ep):
            if not fail:
                env.restart()
                s = env.observe()
            tally["episodes"] += 1
            ep_len = 0
    return tally


def evaluate(policy, invisible, steps, seed, state="unit"):
    """Greedy run of `steps` steps in a fresh world; policy(env) -> move."""
    env = Grid(invisible=invisible, seed=seed, state=state)
    out = {"visible": 0, "invisible": 0, "fail": 0, "closer": 0, "reward": 0.0}
    for _ in range(steps):
        r, _, ev = env.step(policy(env))
        out["reward"] += r
        for k in ("visible", "invisible", "fail", "closer"):
            out[k] += ev[k]
    return out


# =========================================================================== sweep
# Everything below reproduces `copilot train --sweep N` (agents/td3/src/sweep.rs, td3.rs
# attempt_td3, training.rs Validator, eval.rs) with S seeds trained at once.

GRIDS = ("visible", "invisible")
# The random streams of one (master seed, grid) run. Stream k draws from
# numpy.random.default_rng(SeedSequence([master, grid index, k, ...])); INIT seeds the
# torch.Generator of the initialisation with the first 64-bit word of that SeedSequence.
INIT, ENV, EXPLORE, REPLAY, SMOOTH, VALIDATION = range(6)
# The evaluation worlds: default_rng(SeedSequence([EVAL_TAG, i])), the same for every seed and
# agent of a grid. The tag is the value of the Rust EVAL_MASTER_SEED; the worlds are not the
# Rust ones (other generator).
EVAL_TAG = 0x000E_7A15_EED5
BAR_RATIO = 0.9  # eval.rs: the quality bar is >= 90% of the oracle's targets and no fail
EXPLORE_BLOCK = 1000  # environment steps of exploration noise drawn at once per seed
UPDATE_BLOCK = 100  # updates of replay indices and smoothing noise drawn at once per seed


def entropy(master, grid, stream, *index):
    return [int(master), GRIDS.index(grid), stream, *index]


def torch_seed(master, grid):
    """The torch.Generator seed of one (master, grid) run's initialisation."""
    ss = np.random.SeedSequence(entropy(master, grid, INIT))
    return int(ss.generate_state(1, np.uint64)[0])


DX = np.array([m[0] for m in MOVES])
DY = np.array([m[1] for m in MOVES])


class VecGrid:
    """E independent grids (the rules of Grid and agents/env/src/grid.rs) stepped together.

    World e draws only from its own two streams (SeedSequence(entropy[e]).spawn(2)): a tape of
    candidate cells (rejected while taken by the player or a target, as random_free_cell does) and
    one Bernoulli(p_invisible) per step for the invisible target. So a world does not depend on
    which other worlds share the batch. reset() replays a world from its start (the validation
    worlds are the same world at every validation, as the Rust Validator rebuilds them from their
    seeds); the tape is kept, so a replay costs no new draws.
    """

    CHUNK = 512  # candidate cells drawn per world whenever one world runs out

    def __init__(self, entropies, invisible, steps, size=16, p_invisible=0.01):
        self.size = size
        self.spawn = size // 2
        self.E = len(entropies)
        self.inv = np.broadcast_to(np.asarray(invisible, dtype=bool), (self.E,)).copy()
        self.gens = []
        self.bern = np.zeros((self.E, steps), dtype=bool)
        for e, ent in enumerate(entropies):
            cells, bern = np.random.SeedSequence(ent).spawn(2)
            self.gens.append(np.random.default_rng(cells))
            if self.inv[e]:
                self.bern[e] = np.random.default_rng(bern).random(steps) < p_invisible
        self.cells = np.zeros((self.E, 0, 2), dtype=np.int8)
        self.reset()

    def reset(self):
        """Every world back to its first step."""
        E = self.E
        self.ptr = np.zeros(E, dtype=np.int64)
        self.t = 0
        self.px = np.full(E, self.spawn)
        self.py = np.full(E, self.spawn)
        self.tx = np.full(E, self.spawn)  # no target yet: the spawn cell is excluded anyway
        self.ty = np.full(E, self.spawn)
        self.has_h = np.zeros(E, dtype=bool)
        self.hx = np.zeros(E, dtype=np.int64)
        self.hy = np.zeros(E, dtype=np.int64)
        self._draw(np.arange(E), target=True)

    def keep(self, idx):
        """Only worlds idx from now on (in that order)."""
        self.E = len(idx)
        self.gens = [self.gens[i] for i in idx]
        for k in ("inv", "bern", "cells", "ptr", "px", "py", "tx", "ty", "has_h", "hx", "hy"):
            setattr(self, k, getattr(self, k)[idx])

    def _extend(self):
        new = [g.integers(0, self.size, size=(self.CHUNK, 2), dtype=np.int8) for g in self.gens]
        self.cells = np.concatenate((self.cells, np.stack(new)), axis=1)

    def _draw(self, idx, target):
        """A new target (target=True) or invisible target for worlds idx: the next candidate cell
        of each world's tape that holds neither the player nor a target."""
        pending = idx
        while pending.size:
            if self.ptr[pending].max() >= self.cells.shape[1]:
                self._extend()
            c = self.cells[pending, self.ptr[pending]].astype(np.int64)
            self.ptr[pending] += 1
            cx, cy = c[:, 0], c[:, 1]
            taken = (((cx == self.px[pending]) & (cy == self.py[pending]))
                     | ((cx == self.tx[pending]) & (cy == self.ty[pending]))
                     | (self.has_h[pending] & (cx == self.hx[pending]) & (cy == self.hy[pending])))
            done, free = pending[~taken], ~taken
            if target:
                self.tx[done], self.ty[done] = cx[free], cy[free]
            else:
                self.hx[done], self.hy[done] = cx[free], cy[free]
            pending = pending[taken]

    def restart(self, idx):
        """A new episode in worlds idx (a time limit; a fail restarts by itself)."""
        self.px[idx] = self.spawn
        self.py[idx] = self.spawn
        self.has_h[idx] = False
        self._draw(idx, target=True)

    def coords(self):
        return np.stack((self.px, self.py, self.tx, self.ty), axis=1)

    def oracle_moves(self):
        """eval.rs's oracle (shortest_path_move): along the axis with the larger distance, x on
        ties."""
        dx, dy = self.tx - self.px, self.ty - self.py
        return np.where(np.abs(dx) >= np.abs(dy), np.where(dx > 0, 1, 0), np.where(dy > 0, 3, 2))

    def step(self, moves):
        """One move per world; returns (reward, fail, visible hit, invisible hit)."""
        n = self.size
        nx, ny = self.px + DX[moves], self.py + DY[moves]
        fail = (nx < 0) | (nx >= n) | (ny < 0) | (ny >= n)
        ok = ~fail
        before = np.abs(self.px - self.tx) + np.abs(self.py - self.ty)
        after = np.abs(nx - self.tx) + np.abs(ny - self.ty)
        self.px = np.where(ok, nx, self.spawn)  # a fail restarts at the spawn cell
        self.py = np.where(ok, ny, self.spawn)
        inv_hit = ok & self.has_h & (self.px == self.hx) & (self.py == self.hy)
        vis_hit = ok & (self.px == self.tx) & (self.py == self.ty)
        closer, away = ok & (after < before), ok & (after > before)
        reward = np.where(vis_hit, 1.0, np.where(closer, 0.5, np.where(away, -0.5, 0.0)))
        reward = np.where(fail, -10.0, reward + 10.0 * inv_hit).astype(np.float32)
        self.has_h &= ~(inv_hit | fail)
        redraw = np.flatnonzero(vis_hit | fail)
        if redraw.size:
            self._draw(redraw, target=True)
        # No appearance on a fail (the episode restarted) nor on the step that collected one.
        if self.t < self.bern.shape[1]:
            appear = np.flatnonzero(ok & self.inv & ~self.has_h & ~inv_hit & self.bern[:, self.t])
            if appear.size:
                self._draw(appear, target=False)
                self.has_h[appear] = True
        self.t += 1
        return reward, fail, vis_hit, inv_hit


def to_moves(mapping, a):
    """ActionMapping::to_move for a batch of outputs [..., A] (first entry on ties)."""
    if mapping == "dir2":
        a = np.stack((-a[..., 0], a[..., 0], -a[..., 1], a[..., 1]), axis=-1)
    return np.argmax(a, axis=-1)


# --------------------------------------------------------------------------- batched networks
def init_mlp(gens, sizes):
    """One MLP per generator, stacked: weights [S, out, in] (nn.Linear's layout), biases
    [S, out, 1]. nn.Linear's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and
    biases, drawn as nn.Linear draws them (weight, then bias, layer by layer) from each seed's
    own generator."""
    params = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        k = 1.0 / math.sqrt(fan_in)
        w, b = [], []
        for g in gens:
            w.append(torch.empty(fan_out, fan_in).uniform_(-k, k, generator=g))
            b.append(torch.empty(fan_out, 1).uniform_(-k, k, generator=g))
        params += [torch.stack(w), torch.stack(b)]
    return params


def mlp(params, x):
    """ReLU hidden layers, linear output, for each of the stacked networks. Feature-major, as
    td3.rs's matrices: x is [S, in, n] (n samples as columns), W x + b per seed. For these
    sizes MKL's batched GEMM is 1.5 to 10 times faster this way round than with [S, n, in]."""
    last = len(params) // 2 - 1
    for i in range(0, len(params), 2):
        x = torch.baddbmm(params[i + 1], params[i], x)
        if i // 2 < last:
            x = x.relu()
    return x


class BatchedTD3:
    """S independent TD3 learners (the update of td3.rs, as TD3 above) held as stacked
    parameters: actor [S, ...], critics [2S, ...] (Q1 of every seed, then Q2), so one bmm runs a
    layer of every seed.

    Independence: each seed's loss depends only on its own parameters, so the gradient of the
    sum of the seeds' losses with respect to seed s's parameters is exactly the gradient of seed
    s's loss; and Adam is elementwise (its moments and step of one parameter entry depend on that
    entry's gradients only), so one Adam over the stacked tensors makes every seed's update the
    one it would make alone. --mode selftest checks it."""

    def __init__(self, cfg, gens):
        self.cfg = cfg
        self.S = len(gens)
        a_dim = 4 if cfg.mapping == "argmax4" else 2
        self.actor = init_mlp(gens, [4, cfg.h1, cfg.h2, a_dim])
        q1 = init_mlp(gens, [4 + a_dim, cfg.h1, cfg.h2, 1])
        q2 = init_mlp(gens, [4 + a_dim, cfg.h1, cfg.h2, 1])
        self.critic = [torch.cat((a, b)) for a, b in zip(q1, q2)]
        for p in self.actor + self.critic:
            p.requires_grad_()
        self.actor_t = [p.detach().clone() for p in self.actor]
        self.critic_t = [p.detach().clone() for p in self.critic]
        self.opt_a = torch.optim.Adam(self.actor, lr=cfg.actor_lr)
        self.opt_c = torch.optim.Adam(self.critic, lr=cfg.critic_lr)
        self.view, self.actor_view = critic_views(cfg, dim=1)
        self.its = 0

    @torch.no_grad()
    def act(self, s):
        """Deterministic actor outputs for one state per seed: s [S, 4] -> [S, A]."""
        return torch.tanh(mlp(self.actor, s.unsqueeze(2)))[:, :, 0]

    def update(self, s, a, s2, r, not_done, noise):
        """One TD3 iteration of every seed on its own batch, feature-major ([S, features, B]);
        noise is the standard normal draw of the target policy smoothing."""
        c, S = self.cfg, self.S
        self.its += 1
        with torch.no_grad():
            smooth = (noise * c.policy_noise).clamp_(-c.noise_clip, c.noise_clip)
            a2 = (torch.tanh(mlp(self.actor_t, s2)) + smooth).clamp_(-1.0, 1.0)
            qt = mlp(self.critic_t, torch.cat((s2, self.view(a2)), 1).repeat(2, 1, 1))
            y = r + not_done * c.discount * torch.minimum(qt[:S], qt[S:])
        q = mlp(self.critic, torch.cat((s, self.view(a)), 1).repeat(2, 1, 1))
        # Per seed MSE(Q1, y) + MSE(Q2, y) (a mean over its batch), summed over the seeds.
        loss = (q - y.repeat(2, 1, 1)).square().mean((1, 2)).sum()
        self.opt_c.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_c.step()
        if self.its % c.policy_freq == 0:
            q1 = [p[:S] for p in self.critic]
            pa = torch.tanh(mlp(self.actor, s))
            loss = -mlp(q1, torch.cat((s, self.actor_view(pa)), 1)).mean((1, 2)).sum()
            # Only the actor's gradient: the critics' stays out, as in td3.rs.
            for p, g in zip(self.actor, torch.autograd.grad(loss, self.actor)):
                p.grad = g
            self.opt_a.step()
            with torch.no_grad():
                for net, tgt in ((self.actor, self.actor_t), (self.critic, self.critic_t)):
                    for p, tp in zip(net, tgt):
                        tp.lerp_(p, c.tau)  # tp += tau * (p - tp), as soft_update_from

    def keep(self, idx):
        """Only seeds idx from now on: parameters, targets and Adam moments are cut down to them,
        so the remaining seeds continue exactly as before."""
        ia = torch.as_tensor(idx, dtype=torch.long)
        ic = torch.cat((ia, ia + self.S))

        def cut(params, opt, ix, lr):
            new = [p.detach()[ix].clone().requires_grad_() for p in params]
            nopt = torch.optim.Adam(new, lr=lr)
            for p, q in zip(params, new):
                st = opt.state.get(p)
                if st:
                    nopt.state[q] = {k: v.clone() if v.dim() == 0 else v[ix].clone()
                                     for k, v in st.items()}
            return new, nopt

        self.actor, self.opt_a = cut(self.actor, self.opt_a, ia, self.cfg.actor_lr)
        self.critic, self.opt_c = cut(self.critic, self.opt_c, ic, self.cfg.critic_lr)
        self.actor_t = [p[ia].clone() for p in self.actor_t]
        self.critic_t = [p[ic].clone() for p in self.critic_t]
        self.S = len(idx)


@torch.no_grad()
def greedy(actor, grid, worlds, steps, cfg):
    """Each seed's actor (stacked [S, ...]) greedily on its own `worlds` worlds of grid (seed
    major) for `steps` steps from their start; per seed (visible targets, fails)."""
    grid.reset()
    S = grid.E // worlds
    vis = np.zeros(grid.E, dtype=np.int64)
    fails = np.zeros(grid.E, dtype=np.int64)
    for _ in range(steps):
        x = torch.from_numpy(encode_state(grid.coords(), cfg.state).reshape(S, worlds, 4))
        a = torch.tanh(mlp(actor, x.transpose(1, 2))).transpose(1, 2).reshape(grid.E, -1).numpy()
        _, f, v, _ = grid.step(to_moves(cfg.mapping, a))
        vis += v
        fails += f
    return vis.reshape(S, worlds).sum(1), fails.reshape(S, worlds).sum(1)


def oracle_targets(grid, worlds, steps):
    """The oracle's visible targets per group of `worlds` worlds."""
    grid.reset()
    vis = np.zeros(grid.E, dtype=np.int64)
    for _ in range(steps):
        vis += grid.step(grid.oracle_moves())[2]
    return vis.reshape(-1, worlds).sum(1)


def eval_grid(grids, cfg):
    """The evaluation worlds of each seed of a batch (seed major)."""
    ents = [[EVAL_TAG, i] for _ in grids for i in range(cfg.eval_worlds)]
    inv = [g == "invisible" for g in grids for _ in range(cfg.eval_worlds)]
    return VecGrid(ents, inv, cfg.eval_steps)


_EVAL_ORACLE = {}


def eval_oracle(grid, cfg):
    """The oracle's targets on the evaluation worlds of a grid (the same for every seed)."""
    key = (grid, cfg.eval_worlds, cfg.eval_steps)
    if key not in _EVAL_ORACLE:
        _EVAL_ORACLE[key] = int(oracle_targets(eval_grid([grid], cfg), cfg.eval_worlds,
                                               cfg.eval_steps)[0])
    return _EVAL_ORACLE[key]


class SeedBatch:
    """Trains one TD3 per task (grid, master seed) at once, each as attempt_td3 trains one with
    max_attempts = 1, and evaluates it as sweep_one does.

    Every per-seed array holds the active seeds along its first axis. A seed that stops (early,
    at a confirmed validation) is evaluated at once and leaves the batch: all its arrays are cut
    out, so the others go on exactly as they would alone and the batch gets cheaper.

    Training seconds follow the Rust Stopwatch (validation, evaluation and bookkeeping
    excluded). A seed's train_seconds is its share of the batch: every stretch of training time
    divided among the seeds active in it (their sum is the batch's training time);
    wall_seconds is the whole stretch, the time the seed waited for its result."""

    def __init__(self, tasks, cfg, emit=None, force_stop=None, progress=True):
        self.cfg = cfg
        self.progress = progress
        self.tasks = list(tasks)
        self.emit = emit or (lambda row: None)
        self.force_stop = force_stop or {}  # updates -> task indices (selftest only)
        S = len(self.tasks)
        self.ids = np.arange(S)  # task index of every active seed
        self.a_dim = 4 if cfg.mapping == "argmax4" else 2
        gens = [torch.Generator().manual_seed(torch_seed(m, g)) for g, m in self.tasks]
        self.agent = BatchedTD3(cfg, gens)
        invisible = [g == "invisible" for g, _ in self.tasks]
        self.env = VecGrid([entropy(m, g, ENV) for g, m in self.tasks], invisible,
                           cfg.total_steps)
        self.rng_explore, self.rng_replay, self.rng_smooth = (
            [np.random.default_rng(entropy(m, g, k)) for g, m in self.tasks]
            for k in (EXPLORE, REPLAY, SMOOTH))
        # Validation and confirmation worlds as Validator::new: the first val_worlds of the
        # seed's validation seeds, then confirm_factor times as many.
        W, C = cfg.val_worlds, cfg.val_worlds * cfg.confirm_factor
        vents = [[entropy(m, g, VALIDATION, i) for i in range(W + C)] for g, m in self.tasks]
        self.val = VecGrid([e for v in vents for e in v[:W]],
                           [i for i in invisible for _ in range(W)], cfg.val_steps)
        self.conf = VecGrid([e for v in vents for e in v[W:]],
                            [i for i in invisible for _ in range(C)], cfg.val_steps)
        self.val_oracle = oracle_targets(self.val, W, cfg.val_steps)
        self.conf_oracle = (oracle_targets(self.conf, C, cfg.val_steps) if C
                            else np.zeros(S, dtype=np.int64))
        for g in set(g for g, _ in self.tasks):
            eval_oracle(g, cfg)
        # The buffer never wraps within a run when the capacity exceeds total_steps (as in
        # attempt_td3); D = s, a, s', r, not_done.
        self.cap = min(cfg.buffer, cfg.total_steps)
        self.buf = np.zeros((S, self.cap, 10 + self.a_dim), dtype=np.float32)
        self.ep_len = np.zeros(S, dtype=np.int64)
        self.train_s = np.zeros(S)
        self.wall_s = np.zeros(S)
        self.bar = np.full((S, 2), np.nan)  # (train seconds, updates) at the first bar
        self.has_best = np.zeros(S, dtype=bool)
        self.best_key = np.zeros((S, 2), dtype=np.int64)  # (fails, targets) of the best
        self.best = [p.detach().clone() for p in self.agent.actor]
        self.curves = [[] for _ in self.tasks]
        self.rows = [None] * S
        self.weights = [None] * S
        self.train_seconds = 0.0  # the batch's, validation excluded
        self.warmup_seconds = 0.0
        self.seed_updates = 0  # updates summed over the seeds

    # ----------------------------------------------------------------- blocks of random draws
    # Drawn per seed in fixed-size blocks, so a seed's draws are a function of its own streams
    # only (not of the batch or of when other seeds stop).
    def _explore_block(self):
        A = self.a_dim
        self.u_explore = np.stack([g.random((EXPLORE_BLOCK, 1 + A)) for g in self.rng_explore])
        self.n_explore = np.stack([g.standard_normal((EXPLORE_BLOCK, A), dtype=np.float32)
                                   for g in self.rng_explore])

    def _update_block(self):
        B, A = self.cfg.batch, self.a_dim
        self.u_replay = np.stack([g.random((UPDATE_BLOCK, B)) for g in self.rng_replay])
        self.n_smooth = torch.from_numpy(np.stack(
            [g.standard_normal((UPDATE_BLOCK, A, B), dtype=np.float32) for g in self.rng_smooth]))

    def run(self):
        cfg, A = self.cfg, self.a_dim
        rows_ix = None
        seg = time.perf_counter()
        for t in range(cfg.total_steps):
            k = t % EXPLORE_BLOCK
            if k == 0:
                self._explore_block()
            if t == cfg.warmup:
                self._account(seg)
                self.warmup_seconds = self.train_seconds
                seg = time.perf_counter()
            x = encode_state(self.env.coords(), cfg.state)
            u = self.u_explore[:, k]
            uniform = (2.0 * u[:, 1:] - 1.0).astype(np.float32)  # [-1, 1) as random_range
            if t < cfg.warmup:
                proto = uniform
            else:
                a = self.agent.act(torch.from_numpy(x)).numpy()
                proto = np.clip(a + np.float32(cfg.expl) * self.n_explore[:, k], -1.0, 1.0)
                rand = u[:, 0] < cfg.random_action_prob
                proto[rand] = uniform[rand]
            r, fail, _, _ = self.env.step(to_moves(cfg.mapping, proto))
            # After a fail the world has already restarted; the terminal transition does not
            # bootstrap, so its next state does not matter.
            x2 = encode_state(self.env.coords(), cfg.state)
            row = self.buf[:, t % self.cap]
            row[:, :4], row[:, 4:4 + A], row[:, 4 + A:8 + A] = x, proto, x2
            row[:, 8 + A], row[:, 9 + A] = r, ~fail
            if cfg.max_ep:
                self.ep_len = np.where(fail, 0, self.ep_len + 1)
                cut = np.flatnonzero(self.ep_len >= cfg.max_ep)
                if cut.size:  # a time limit: the stored transition still bootstraps
                    self.env.restart(cut)
                    self.ep_len[cut] = 0
            size = min(t + 1, self.cap)
            if t < cfg.warmup or size < cfg.batch:
                continue
            j = self.agent.its % UPDATE_BLOCK
            if j == 0:
                self._update_block()
            if rows_ix is None or rows_ix.shape[0] != self.agent.S:
                rows_ix = np.arange(self.agent.S)[:, None]
            idx = np.minimum((self.u_replay[:, j] * size).astype(np.int64), size - 1)
            b = torch.from_numpy(self.buf[rows_ix, idx]).transpose(1, 2).contiguous()
            self.agent.update(b[:, :4], b[:, 4:4 + A], b[:, 4 + A:8 + A], b[:, 8 + A:9 + A],
                              b[:, 9 + A:], self.n_smooth[:, j])
            self.seed_updates += self.agent.S
            if cfg.eval_every and self.agent.its % cfg.eval_every == 0:
                self._account(seg)
                self._validate(t + 1)
                if not self.ids.size:
                    return self
                seg = time.perf_counter()
        self._account(seg)
        self._finish(np.ones(self.ids.size, dtype=bool), False, cfg.total_steps)
        return self

    def _account(self, seg):
        dt = time.perf_counter() - seg
        self.train_seconds += dt
        self.train_s += dt / max(self.ids.size, 1)
        self.wall_s += dt

    def _validate(self, env_steps):
        """Validator::validate for every active seed at once, then the seeds that stop leave."""
        cfg, its = self.cfg, self.agent.its
        W, C = cfg.val_worlds, cfg.val_worlds * cfg.confirm_factor
        vis, fails = greedy(self.agent.actor, self.val, W, cfg.val_steps, cfg)
        per_1000 = vis * 1000.0 / (W * cfg.val_steps)
        for i, task in enumerate(self.ids):
            self.curves[task].append([its, round(float(per_1000[i]), 2)])
        at_bar = (fails == 0) & (vis >= BAR_RATIO * self.val_oracle) & np.isnan(self.bar[:, 0])
        self.bar[at_bar] = np.stack((self.train_s[at_bar], np.full(at_bar.sum(), its)), 1)
        ratio = cfg.early_stop_ratio
        stop = (ratio > 0) & (fails == 0) & (vis >= ratio * self.val_oracle)
        if stop.any() and C:  # the confirmation worlds too (all seeds run; only these count)
            cvis, cfails = greedy(self.agent.actor, self.conf, C, cfg.val_steps, cfg)
            stop &= (cfails == 0) & (cvis >= ratio * self.conf_oracle)
        forced = self.force_stop.get(its, ())
        stop |= np.isin(self.ids, list(forced))
        # Fewer fails first, then more targets; ties keep the earlier weights. A seed that stops
        # returns the weights it stops with.
        bf, bv = self.best_key[:, 0], self.best_key[:, 1]
        better = (fails < bf) | ((fails == bf) & (vis > bv))
        improved = stop | ~self.has_best | better
        key = np.stack((fails, vis), 1)
        self.best_key = np.where((~self.has_best | better)[:, None], key, self.best_key)
        self.has_best |= improved
        m = torch.from_numpy(improved)
        for bp, p in zip(self.best, self.agent.actor):
            bp[m] = p.detach()[m]
        if self.progress:
            print(f"td3_torch sweep: {its} updates, {self.ids.size} seeds training, "
                  f"{int(stop.sum())} stop, validation targets/1000 median "
                  f"{float(np.median(per_1000)):.1f}", file=sys.stderr, flush=True)
        if stop.any():
            self._finish(stop, True, env_steps)

    def _finish(self, mask, stopped_early, env_steps):
        """Evaluate the seeds of mask (their chosen weights, as sweep_one) and drop them."""
        cfg = self.cfg
        idx = np.flatnonzero(mask)
        sel = torch.from_numpy(idx)
        chosen = torch.from_numpy(self.has_best[idx])
        weights = [torch.where(chosen.view(-1, 1, 1), b[sel], p.detach()[sel])
                   for b, p in zip(self.best, self.agent.actor)]
        grids = [self.tasks[self.ids[i]][0] for i in idx]
        vis, fails = greedy(weights, eval_grid(grids, cfg), cfg.eval_worlds, cfg.eval_steps, cfg)
        for n, i in enumerate(idx):
            task = int(self.ids[i])
            grid, master = self.tasks[task]
            oracle = eval_oracle(grid, cfg)
            ratio = vis[n] / oracle if oracle else 0.0
            bar_s, bar_u = self.bar[i]
            row = {
                "agent": "td3-torch", "grid": grid, "master_seed": int(master),
                "training_seed": torch_seed(master, grid), "attempts": 1,
                "updates": self.agent.its, "env_steps": int(env_steps),
                "train_seconds": round(float(self.train_s[i]), 3),
                "wall_seconds": round(float(self.wall_s[i]), 3),
                "seconds_to_bar": None if np.isnan(bar_s) else round(float(bar_s), 3),
                "updates_to_bar": None if np.isnan(bar_u) else int(bar_u),
                "stopped_early": bool(stopped_early),
                "targets": int(vis[n]), "oracle_targets": oracle, "ratio": round(float(ratio), 4),
                "fails": int(fails[n]),
                "success": bool(fails[n] == 0 and vis[n] >= BAR_RATIO * oracle),
                "curve": self.curves[task],
            }
            self.rows[task] = row
            self.weights[task] = [w[n].numpy().copy() for w in weights]
            self.emit(row)
        self._keep(np.flatnonzero(~mask))

    def _keep(self, idx):
        W, C = self.cfg.val_worlds, self.cfg.val_worlds * self.cfg.confirm_factor
        self.agent.keep(idx)
        self.env.keep(idx)
        self.val.keep((idx[:, None] * W + np.arange(W)).ravel())
        self.conf.keep((idx[:, None] * C + np.arange(C)).ravel())
        for k in ("rng_explore", "rng_replay", "rng_smooth"):
            setattr(self, k, [getattr(self, k)[i] for i in idx])
        for k in ("ids", "buf", "ep_len", "train_s", "wall_s", "bar", "has_best", "best_key",
                  "val_oracle", "conf_oracle", "u_explore", "n_explore", "u_replay"):
            if hasattr(self, k):
                setattr(self, k, getattr(self, k)[idx])
        ti = torch.from_numpy(idx)
        self.best = [b[ti] for b in self.best]
        if hasattr(self, "n_smooth"):
            self.n_smooth = self.n_smooth[ti]


def median(v):
    return statistics.median(v) if v else None


def summarise(rows):
    """SweepSummary per grid (sweep.rs summarise), in the order the grids first appear."""
    out = []
    for g in dict.fromkeys(r["grid"] for r in rows):
        of = [r for r in rows if r["grid"] == g]
        ok = [r for r in of if r["success"]]
        secs = [r["train_seconds"] for r in ok]
        out.append({
            "grid": g, "seeds": len(of), "successes": len(ok),
            "success_rate": round(len(ok) / len(of), 4),
            "median_seconds": median(secs), "max_seconds": max(secs) if secs else None,
            "median_updates": median([r["updates"] for r in ok]),
            "median_ratio": median([r["ratio"] for r in of]),
            "median_wall_seconds": median([r["wall_seconds"] for r in ok]),
        })
    return out


CSV_COLUMNS = ("agent", "grid", "master_seed", "training_seed", "attempts", "updates",
               "env_steps", "train_seconds", "seconds_to_bar", "updates_to_bar", "targets",
               "oracle_targets", "ratio", "fails", "success")


def run_sweep(args):
    grids = GRIDS if args.env == "both" else (args.env,)
    tasks = [(g, m) for g in grids for m in range(1, args.seeds + 1)]
    per = args.batch_seeds or len(tasks)
    emit = lambda row: print(json.dumps(row), flush=True)  # noqa: E731
    t0 = time.perf_counter()
    rows, tput = [], {"train_seconds": 0.0, "warmup_seconds": 0.0, "seed_updates": 0,
                      "batched_updates": 0}
    for i in range(0, len(tasks), per):
        b = SeedBatch(tasks[i:i + per], args, emit).run()
        rows += b.rows
        tput["train_seconds"] += b.train_seconds
        tput["warmup_seconds"] += b.warmup_seconds
        tput["seed_updates"] += b.seed_updates
        tput["batched_updates"] += b.agent.its
    learn = tput["train_seconds"] - tput["warmup_seconds"]
    tput = {k: round(v, 3) if isinstance(v, float) else v for k, v in tput.items()}
    tput.update(
        batch_seeds=min(per, len(tasks)),
        # Learning phase (updates and their environment steps, validation excluded).
        updates_per_s_per_seed=round(tput["batched_updates"] / learn, 1) if learn > 0 else None,
        updates_per_s_total=round(tput["seed_updates"] / learn, 1) if learn > 0 else None)
    config = {k: getattr(args, k) for k in CONFIG_KEYS}
    res = {"impl": "scripts/peers/td3_torch.py (PyTorch)", "mode": "sweep",
           "seeds": args.seeds, "grids": list(grids), "summaries": summarise(rows),
           "wall_seconds": round(time.perf_counter() - t0, 3), "throughput": tput,
           "torch": torch.__version__, "numpy": np.__version__, "config": config}
    if args.out:
        with open(args.out, "w") as f:
            json.dump({**res, "rows": rows}, f, indent=1)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(CSV_COLUMNS)
            for r in rows:
                # As sweep.rs's rows_csv writes them: empty for none, lower-case booleans.
                w.writerow(["" if r[k] is None else str(r[k]).lower() if isinstance(r[k], bool)
                            else r[k] for k in CSV_COLUMNS])
    return res


def run_selftest(args):
    """Three checks of the sweep's training.

    1. Batched = alone: a batch of three seeds (both grids; the second forced to stop at the
       first validation, so cutting a batch down is covered) against each seed trained alone;
       the returned weights and the rows must agree.
    2. BatchedTD3 = TD3: two stacked learners against two TD3 instances (nn.Module, the code of
       bench/loop/learn) with the same initial weights, fed the same batches and smoothing noise,
       for each critic input and actor gradient."""
    cfg = copy.copy(args)
    for k, v in dict(total_steps=1500, warmup=300, batch=32, eval_every=300, val_worlds=2,
                     confirm_factor=1, val_steps=200, eval_worlds=2, eval_steps=200).items():
        setattr(cfg, k, v)
    tasks = [("visible", 1), ("invisible", 2), ("visible", 3)]
    together = SeedBatch(tasks, cfg, force_stop={300: {1}}, progress=False).run()
    diff, same_rows = 0.0, True
    keys = ("updates", "env_steps", "targets", "fails", "curve", "stopped_early")
    for i, task in enumerate(tasks):
        force = {300: {0}} if i == 1 else {}
        alone = SeedBatch([task], cfg, force_stop=force, progress=False).run()
        for a, b in zip(together.weights[i], alone.weights[0]):
            diff = max(diff, float(np.abs(a - b).max()))
        same_rows &= all(together.rows[i][k] == alone.rows[0][k] for k in keys)

    def linears(module):
        return [m for m in module.modules() if isinstance(m, nn.Linear)]

    def load(layers, params, s):
        with torch.no_grad():
            for lin, (w, b) in zip(layers, zip(params[0::2], params[1::2])):
                lin.weight.copy_(w[s])
                lin.bias.copy_(b[s, :, 0])

    ref_diff = {}
    for ca, ag in (("proto", "exact"), ("softmax", "exact"), ("softmax", "straight_through")):
        c = copy.copy(cfg)
        c.critic_action, c.actor_gradient, c.batch = ca, ag, 64
        gens = [torch.Generator().manual_seed(k) for k in (11, 12)]
        batched = BatchedTD3(c, gens)
        refs = []
        for s in range(2):
            ref = TD3(4, 4, c.h1, c.h2, lr=c.actor_lr, critic_lr=c.critic_lr,
                      discount=c.discount, tau=c.tau, policy_noise=c.policy_noise,
                      noise_clip=c.noise_clip, policy_freq=c.policy_freq, views=critic_views(c))
            load(linears(ref.actor), batched.actor, s)
            load(linears(ref.critic.q1), batched.critic, s)
            load(linears(ref.critic.q2), batched.critic, 2 + s)
            ref.actor_target.load_state_dict(ref.actor.state_dict())
            ref.critic_target.load_state_dict(ref.critic.state_dict())
            refs.append(ref)
        g = torch.Generator().manual_seed(5)
        for _ in range(8):
            s_, a, s2 = (torch.rand(2, c.batch, 4, generator=g) for _ in range(3))
            a, r = 2 * a - 1, torch.randn(2, c.batch, 1, generator=g)
            nd = (torch.rand(2, c.batch, 1, generator=g) > 0.1).float()
            noise = torch.randn(2, c.batch, 4, generator=g)
            fm = lambda x: x.transpose(1, 2).contiguous()  # noqa: E731
            batched.update(fm(s_), fm(a), fm(s2), fm(r), fm(nd), fm(noise))
            for s, ref in enumerate(refs):
                ref.learn(s_[s], a[s], s2[s], r[s], nd[s], noise[s])
        worst = 0.0
        for s, ref in enumerate(refs):
            pairs = ((batched.actor, s, ref.actor), (batched.critic, s, ref.critic.q1),
                     (batched.critic, 2 + s, ref.critic.q2))
            for params, k, module in pairs:
                for lin, w, b in zip(linears(module), params[0::2], params[1::2]):
                    with torch.no_grad():
                        worst = max(worst, float((lin.weight - w[k]).abs().max()),
                                    float((lin.bias - b[k, :, 0]).abs().max()))
        ref_diff[f"{ca}/{ag}"] = worst

    # 3. The actor's gradient through the softmax against td3.rs's formulas.
    g = torch.Generator().manual_seed(7)
    p = (2 * torch.rand(64, 4, generator=g) - 1).requires_grad_()
    dq = torch.randn(64, 4, generator=g)
    t = cfg.critic_temperature
    sm = softmax_t(p.detach(), t)
    exact = sm * (dq - (sm * dq).sum(-1, keepdim=True)) / t
    centred = dq - dq.mean(-1, keepdim=True)
    grad_diff = {}
    for name, fn, want in (("exact", softmax_t, exact), ("straight_through", straight_through,
                                                         centred)):
        got, = torch.autograd.grad((fn(p, t) * dq).sum(), p)
        grad_diff[name] = float((got - want).abs().max() / want.abs().max())
    ok = (diff <= 1e-6 and same_rows and max(ref_diff.values()) <= 1e-5
          and max(grad_diff.values()) <= 1e-5)
    return {"mode": "selftest", "batched_vs_alone_max_abs_weight_diff": diff,
            "batched_vs_alone_rows_equal": same_rows, "batched_vs_td3_max_abs_diff": ref_diff,
            "softmax_gradient_rel_diff": grad_diff, "ok": ok, "torch": torch.__version__}


# Every hyper-parameter a sweep runs with (its JSON's "config").
CONFIG_KEYS = ("preset", "mapping", "discount", "actor_lr", "critic_lr", "critic_action",
               "critic_temperature", "actor_gradient", "random_action_prob", "state", "warmup",
               "total_steps", "max_ep", "batch", "buffer", "expl", "tau", "policy_noise",
               "noise_clip", "policy_freq", "h1", "h2", "eval_every", "val_worlds", "val_steps",
               "confirm_factor", "early_stop_ratio", "eval_worlds", "eval_steps", "threads")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mode", choices=("bench", "loop", "learn", "sweep", "selftest"),
                    default="bench")
    ap.add_argument("--preset", choices=tuple(PRESETS), default="sfujim",
                    help="hyper-parameter defaults: sfujim (the authors') or copilot "
                         "(config/td3.toml [td3]); explicit flags override them")
    ap.add_argument("--mapping", choices=("argmax4", "dir2"), default="argmax4")
    ap.add_argument("--env", choices=("visible", "invisible", "both"), default=None,
                    help="training world (loop, learn: default visible) or grids (sweep: "
                         "default both)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--updates", type=int, default=5000, help="timed updates (bench)")
    ap.add_argument("--steps", type=int, default=20000, help="timed environment steps (loop, learn)")
    ap.add_argument("--seed", type=int, default=0, help="seed of bench, loop and learn")
    # Preset-controlled (None: the preset's value).
    ap.add_argument("--warmup", "--start", dest="warmup", type=int, default=None,
                    help="uniformly random steps before learning (warmup_steps)")
    ap.add_argument("--total-steps", type=int, default=None,
                    help="environment steps of a sweep's training, warm-up included")
    ap.add_argument("--batch", type=int, default=None)
    ap.add_argument("--expl", type=float, default=None, help="std of the exploration noise")
    ap.add_argument("--lr", type=float, default=None,
                    help="Adam learning rate of the actor and the critics")
    ap.add_argument("--actor-lr", type=float, default=None)
    ap.add_argument("--critic-lr", type=float, default=None)
    ap.add_argument("--discount", type=float, default=None)
    ap.add_argument("--tau", type=float, default=None)
    ap.add_argument("--policy-noise", type=float, default=None)
    ap.add_argument("--noise-clip", type=float, default=None)
    ap.add_argument("--policy-freq", type=int, default=None, help="policy_delay")
    ap.add_argument("--h1", type=int, default=None)
    ap.add_argument("--h2", type=int, default=None)
    ap.add_argument("--max-ep", type=int, default=None,
                    help="time limit of a training episode in steps (0: only a fail ends one)")
    ap.add_argument("--critic-action", choices=("proto", "softmax"), default=None,
                    help="what the critics see of a proto-action")
    ap.add_argument("--critic-temperature", type=float, default=None, help="T of softmax")
    ap.add_argument("--actor-gradient", choices=("exact", "straight_through"), default=None,
                    help="how the actor's gradient passes the softmax")
    ap.add_argument("--random-action-prob", type=float, default=None,
                    help="per step after the warm-up, a uniform proto-action instead")
    ap.add_argument("--state", choices=("unit", "centered", "cells"), default=None,
                    help="scaling of the four coordinates")
    ap.add_argument("--eval-every", type=int, default=None,
                    help="sweep: greedy validation every this many updates (0: never)")
    # The Rust trainer's validation and evaluation (both presets).
    ap.add_argument("--buffer", type=int, default=1_000_000, help="replay capacity (sweep)")
    ap.add_argument("--val-worlds", type=int, default=10, help="validation worlds (eval_seeds)")
    ap.add_argument("--val-steps", type=int, default=1000, help="steps per validation world")
    ap.add_argument("--confirm-factor", type=int, default=3,
                    help="confirmation worlds per validation world")
    ap.add_argument("--early-stop-ratio", type=float, default=None,
                    help="stop at this fraction of the oracle's targets with 0 fails (0: never; "
                         "preset: copilot 0.99, sfujim 0.97)")
    ap.add_argument("--eval-worlds", type=int, default=20, help="evaluation worlds (sweep)")
    ap.add_argument("--eval-steps", type=int, default=1000,
                    help="steps per evaluation world (sweep, learn)")
    ap.add_argument("--seeds", type=int, default=20, help="sweep: master seeds 1..N")
    ap.add_argument("--batch-seeds", type=int, default=0,
                    help="sweep: seeds trained at once (0: all of them)")
    ap.add_argument("--out", default=None, help="sweep: write rows and summary as JSON here")
    ap.add_argument("--csv", default=None, help="sweep: write the rows as CSV here")
    args = ap.parse_args(argv)

    for k in ("actor_lr", "critic_lr"):
        if getattr(args, k) is None and args.lr is not None:
            setattr(args, k, args.lr)
    for k, v in PRESETS[args.preset].items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.env is None:
        args.env = "both" if args.mode == "sweep" else "visible"
    if args.env == "both" and args.mode in ("loop", "learn"):
        ap.error("--env both is for --mode sweep")
    if args.critic_action == "softmax" and args.mapping != "argmax4":
        ap.error('--critic-action softmax needs --mapping argmax4 (as td3.rs)')
    if args.mode in ("sweep", "selftest") and args.total_steps <= args.warmup:
        ap.error("--total-steps must exceed --warmup")
    return args


def main():
    args = parse_args()
    torch.set_num_threads(args.threads)
    try:
        torch.set_num_interop_threads(args.threads)
    except RuntimeError:  # only allowed before any parallel work; harmless to skip
        pass
    if args.mode == "sweep":
        print(json.dumps(run_sweep(args)))
        return
    if args.mode == "selftest":
        res = run_selftest(args)
        print(json.dumps(res))
        sys.exit(0 if res["ok"] else 1)

    torch.manual_seed(args.seed)
    np.random.seed(args.seed)  # replay sampling and exploration noise (as in sfujim/TD3)

    s_dim, a_dim = 4, (4 if args.mapping == "argmax4" else 2)
    agent = TD3(s_dim, a_dim, args.h1, args.h2, lr=args.actor_lr, critic_lr=args.critic_lr,
                discount=args.discount, tau=args.tau, policy_noise=args.policy_noise,
                noise_clip=args.noise_clip, policy_freq=args.policy_freq,
                views=critic_views(args))
    buf = Replay(s_dim, a_dim)
    same_lr = args.actor_lr == args.critic_lr
    res = {"impl": "scripts/peers/td3_torch.py (PyTorch)", "mode": args.mode,
           "mapping": args.mapping, "threads": args.threads, "batch": args.batch,
           "hidden": [args.h1, args.h2], "policy_delay": args.policy_freq,
           "lr": args.actor_lr if same_lr else [args.actor_lr, args.critic_lr],
           "discount": args.discount, "tau": args.tau, "torch": torch.__version__,
           "numpy": np.__version__, "preset": args.preset, "critic_action": args.critic_action,
           "random_action_prob": args.random_action_prob, "state": args.state}

    if args.mode == "bench":
        random_steps(Grid(seed=args.seed, state=args.state), buf, a_dim, args.mapping, 10_000,
                     args.max_ep)
        for _ in range(200):
            agent.update(buf, args.batch)
        t0 = time.perf_counter()
        for _ in range(args.updates):
            agent.update(buf, args.batch)
        dt = time.perf_counter() - t0
        res.update(updates=args.updates, seconds=round(dt, 3),
                   updates_per_s=round(args.updates / dt, 1))
    else:
        env = Grid(invisible=args.env == "invisible", seed=args.seed, state=args.state)
        random_steps(env, buf, a_dim, args.mapping, args.warmup, args.max_ep)
        env.restart()
        t0 = time.perf_counter()
        tally = train_steps(agent, env, buf, args, a_dim)
        dt = time.perf_counter() - t0
        res.update(env=args.env, start=args.warmup, expl=args.expl, env_steps=args.steps,
                   updates=agent.iterations, seconds=round(dt, 3),
                   steps_per_s=round(args.steps / dt, 1), **tally)
        if args.mode == "learn":
            greedy_move = lambda e: to_move(args.mapping, agent.act(e.observe()))  # noqa: E731
            oracle = lambda e: e.oracle_move()  # noqa: E731
            for name, inv in (("visible", False), ("invisible", True)):
                seed = 1000 + args.seed
                res[f"eval_{name}"] = evaluate(greedy_move, inv, args.eval_steps, seed, args.state)
                res[f"eval_{name}"]["oracle_visible"] = evaluate(oracle, inv, args.eval_steps, seed)["visible"]
    print(json.dumps(res))


if __name__ == "__main__":
    main()
