"""Python reference of the firmware's learning core (firmware/src/agent.c, qlearn.c, explore.c): the
paper's equations (1)-(3) in the same fixed point, with the same tables, PRNG and choices, so a host build of
the C code and this module must produce identical Q tables and identical actions (tests/firmware/test_firmware_host.py).

Formats (docs/firmware.md): Q i16 Q3.12; alpha, gamma, nu, shaping, q_range u8 Q0.8; T, mu, mu / nu u16 Q8.8;
potential u16 Q3.12; Boltzmann weights u8 (255 = e^0). Each part of the improved method follows its CONFIG
feature switch (FEATURE_*).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

from rig.board.protocol import mu_over_nu  # the host's division of equation 2's n = 0 case (CONFIG mu / nu)

N_ACTIONS = 8
MAX_CELLS = 256
Q_ONE = 4096
Q_MAX = 32767
Q_MIN = -32768
EXP_INDEX_SHIFT = 6
EXP_WEIGHTS = 256
BONUS_M_MAX = 255
VISIT_MAX = 255
RECIP_NUMERATOR = 256
ALL_ACTIONS = 0xFF
ACTION_NONE = 0xFF
ENERGY_COLLISION_THRESHOLD = 3
FLAG_BUMP, FLAG_AT_GOAL, FLAG_EPISODE_START, FLAG_EPISODE_END = 0x01, 0x02, 0x04, 0x08
MODE_IDLE, MODE_LEARNING, MODE_BEHAVING = 0, 1, 2
FEATURE_DIRECTED, FEATURE_SHAPING, FEATURE_MASK, FEATURE_RANDOM_Q = 0x01, 0x02, 0x04, 0x08
FEATURE_MANHATTAN = 0x10
FEATURES_ALL = 0x1F
METHOD_SIMPLIFIED, METHOD_IMPROVED = 0x00, 0x07

_GEN = Path(__file__).resolve().parents[2] / "firmware" / "tools" / "gen_tables.py"
_spec = importlib.util.spec_from_file_location("gen_tables", _GEN)
gen_tables = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_tables)
EXP_TABLE = gen_tables.exp_table()


def wrap16(x: int) -> int:
    """Two's complement i16 of the low 16 bits."""
    x &= 0xFFFF
    return x - 0x10000 if x & 0x8000 else x


def add_sat(a: int, b: int) -> int:
    return max(Q_MIN, min(Q_MAX, a + b))


def scale_toward_zero(x: int, f: int) -> int:
    """x * f / 256 rounded toward zero (mul_s16_u8_shr8)."""
    return (x * f) >> 8 if x >= 0 else -((-x * f) >> 8)


def isqrt(n: int) -> int:
    r = 0
    while (r + 1) * (r + 1) <= n:
        r += 1
    return r


@dataclass
class Config:
    features: int     # FEATURE_* bits
    alpha: int        # Q0.8 raw
    gamma: int        # Q0.8 raw
    temperature: int  # Q8.8 raw, > 0
    mu: int           # Q8.8 raw
    nu: int           # Q0.8 raw
    seed: int
    width: int
    height: int
    goal: int
    shaping: int      # Q0.8 raw
    q_range: int = 0  # Q0.8 raw: half-width of the random Q start (FEATURE_RANDOM_Q)

    @property
    def mu_unvisited(self) -> int:
        return mu_over_nu(self.mu, self.nu)

    def payload(self) -> bytes:
        import struct
        return struct.pack("<BBBHHHHBBBBB", self.features, self.alpha, self.gamma, self.temperature, self.mu,
                           self.mu_unvisited, self.seed, self.width, self.height, self.goal, self.shaping,
                           self.q_range)


@dataclass
class Agent:
    cfg: Config
    q: list[int] = field(default_factory=list)          # [cell * 8 + a]
    n: list[int] = field(default_factory=list)
    blocked: list[int] = field(default_factory=list)
    last: list[int] = field(default_factory=list)
    mode: int = MODE_IDLE
    clock: int = 0
    prng: int = 1
    have_previous: bool = False
    prev_cell: int = 0
    prev_action: int = 0
    have_energy: bool = False
    prev_energy: int = 0
    reward: int = 0
    rewarded: bool = False

    def __post_init__(self) -> None:
        c = self.cfg
        cells = c.width * c.height
        self.cells = cells
        self.q = [0] * (cells * N_ACTIONS)
        self.n = [0] * (cells * N_ACTIONS)
        self.blocked = [0] * cells
        self.last = [0] * (cells * N_ACTIONS)
        self.recip = [0, 0] + [RECIP_NUMERATOR // k for k in range(2, VISIT_MAX + 1)]
        self.exp_weight = [EXP_TABLE[min((i << EXP_INDEX_SHIFT) // c.temperature, len(EXP_TABLE) - 1)]
                           for i in range(EXP_WEIGHTS)]
        roots = [min(BONUS_M_MAX, isqrt(m << 8)) for m in range(BONUS_M_MAX + 1)]
        self.bonus_scale = [min(Q_MAX, c.mu * r) for r in roots]
        # equation 2 for n = 0 with n replaced by nu: mu sqrt(m) / nu
        self.unvisited_bonus = [min(Q_MAX, c.mu_unvisited * r) for r in roots]
        gr, gc = divmod(c.goal, c.width)
        manhattan = bool(c.features & FEATURE_MANHATTAN)  # the potential's distance (else Chebyshev)
        dmax = c.width + c.height - 2 if manhattan else max(c.width, c.height) - 1
        self.potential = []
        for cell in range(cells):
            r, col = divmod(cell, c.width)
            dr, dc = abs(r - gr), abs(col - gc)
            p = c.shaping * (dmax - (dr + dc if manhattan else max(dr, dc)))
            self.potential.append(Q_MAX if p > (Q_MAX >> 4) else p << 4)
        self.clock = 0
        self.fresh_start()

    def fresh_start(self) -> None:
        """qlearn_start (CONFIG; LOAD with no valid slot after the tables are cleared): the PRNG seeded, and
        with FEATURE_RANDOM_Q the Q table drawn from it in cell-action order."""
        c = self.cfg
        self.prng = c.seed or 1
        if c.features & FEATURE_RANDOM_Q:
            self.q = [scale_toward_zero(wrap16(self.prng_next()) >> 3, c.q_range) for _ in self.q]

    # ---- equation (3) with the bonus of equation (2) -------------------------------------------------------
    def prng_next(self) -> int:
        x = self.prng
        x ^= (x << 7) & 0xFFFF
        x ^= x >> 9
        x ^= (x << 8) & 0xFFFF
        self.prng = x
        return x

    def qplus(self, cell: int, a: int) -> int:
        v = self.q[cell * 8 + a]
        if not self.cfg.features & FEATURE_DIRECTED:
            return v
        count = self.n[cell * 8 + a]
        m = min((self.clock - self.last[cell * 8 + a]) & 0xFFFF, BONUS_M_MAX)
        if count == 0:
            bonus = self.unvisited_bonus[m]
        else:
            bonus = self.bonus_scale[m]
            if count != 1:
                bonus = (bonus * self.recip[count]) >> 8
        return Q_MAX if v > Q_MAX - bonus else v + bonus

    def boltzmann(self, cell: int, allowed: int) -> int:
        acts = [a for a in range(N_ACTIONS) if allowed >> a & 1]
        qp = {a: self.qplus(cell, a) for a in acts}
        best = max(qp.values())
        weight = [0] * N_ACTIONS
        for a in acts:
            d = (best - qp[a]) & 0xFFFF
            if d < (EXP_WEIGHTS << EXP_INDEX_SHIFT):
                weight[a] = self.exp_weight[d >> EXP_INDEX_SHIFT]
        total = sum(weight)
        target = (total * self.prng_next()) >> 16
        cum = 0
        for a in range(N_ACTIONS - 1):
            cum += weight[a]
            if target < cum:
                return a
        return N_ACTIONS - 1

    def argmax(self, cell: int, allowed: int) -> int:
        choice, best = ACTION_NONE, Q_MIN
        for a in range(N_ACTIONS):
            if allowed >> a & 1 and (choice == ACTION_NONE or self.q[cell * 8 + a] > best):
                choice, best = a, self.q[cell * 8 + a]
        return choice

    def note_tried(self, cell: int, a: int) -> None:
        i = cell * 8 + a
        if self.n[i] != VISIT_MAX:
            self.n[i] += 1
        self.last[i] = self.clock
        self.clock = (self.clock + 1) & 0xFFFF

    # ---- equation (1) ---------------------------------------------------------------------------------------
    def update(self, cell: int, a: int, reward: int, nxt: int, terminal: bool) -> None:
        c = self.cfg
        target = Q_ONE if reward > 0 else (-Q_ONE if reward < 0 else 0)
        if c.features & FEATURE_SHAPING:
            f = (0 if terminal else (self.potential[nxt] * c.gamma) >> 8) - self.potential[cell]
            target = add_sat(target, f)
        if not terminal:
            allowed = (~self.blocked[nxt] & 0xFF) if c.features & FEATURE_MASK else ALL_ACTIONS
            if allowed:
                best = self.q[nxt * 8 + self.argmax(nxt, allowed)]
                target = add_sat(target, scale_toward_zero(best, c.gamma))
        i = cell * 8 + a
        old = self.q[i]
        if target >= old:
            self.q[i] = old + (((target - old) * c.alpha) >> 8)
        else:
            self.q[i] = old - (((old - target) * c.alpha) >> 8)

    # ---- one SENSOR frame (agent_step) -------------------------------------------------------------------
    def step(self, cell: int, proximity: int, flags: int, energy: int) -> int:
        masked = self.cfg.features & FEATURE_MASK
        learning = self.mode == MODE_LEARNING
        if flags & FLAG_EPISODE_START:
            self.have_previous = False
        self.reward = 0
        if self.have_previous and self.have_energy:
            if energy > self.prev_energy:
                self.reward = 1
            elif ((self.prev_energy - energy) & 0xFFFF) >= ENERGY_COLLISION_THRESHOLD:
                self.reward = -1
        self.rewarded = self.have_previous
        self.prev_energy = energy
        self.have_energy = True
        if learning:
            if masked:
                self.blocked[cell] |= proximity
                if flags & FLAG_BUMP and self.have_previous:
                    self.blocked[self.prev_cell] |= 1 << self.prev_action
            if self.have_previous:
                self.update(self.prev_cell, self.prev_action, self.reward, cell, bool(flags & FLAG_AT_GOAL))
        if flags & (FLAG_AT_GOAL | FLAG_EPISODE_END):
            self.have_previous = False
            return ACTION_NONE
        allowed = ALL_ACTIONS
        if masked:
            allowed = ~(self.blocked[cell] | proximity) & 0xFF or ALL_ACTIONS
        if learning:
            action = self.boltzmann(cell, allowed)
            self.note_tried(cell, action)
        else:
            action = self.argmax(cell, allowed)
        self.have_previous, self.prev_cell, self.prev_action = True, cell, action
        return action

    def set_mode(self, mode: int) -> None:
        self.mode = mode
        self.have_previous = False

    def greedy_path(self, start: int, max_steps: int = 64, blocked_of=None) -> list[int]:
        """Cells visited following argmax Q (BEHAVING) on an obstacle-free grid from start to the goal."""
        c = self.cfg
        path, cell = [start], start
        for _ in range(max_steps):
            if cell == c.goal:
                break
            r, col = divmod(cell, c.width)
            prox = blocked_of(cell) if blocked_of else 0
            allowed = ALL_ACTIONS
            if c.features & FEATURE_MASK:
                allowed = ~(self.blocked[cell] | prox) & 0xFF or ALL_ACTIONS
            a = self.argmax(cell, allowed)
            dr, dc = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))[a]
            nr, nc = r + dr, col + dc
            if 0 <= nr < c.height and 0 <= nc < c.width:
                cell = nr * c.width + nc
            path.append(cell)
        return path
