"""The data-driven person: a conditional VAE of the human force (thesis sections 2.4, 4.2.2).

    window of the last 40 ticks of (F_h, v, G_H, d2t) --1-D convolutions--> (mu, log var)
    z = mu + sigma eps (training)  |  z = mu + xi(d2t) eps (simulation)
    LSTM([z, d2t]) carried tick to tick --linear--> F_h of the next tick

Loss (thesis Eq. 2.8): reconstruction MSE + ``kl_weight`` x KL(q(z|x) || N(0, I)), on
normalized force. The latent noise of simulation shrinks near the target,
xi(d2t) = xi_0 (1 - exp(-|d2t| / lambda)), so the cart can still be parked.

``CVAEHuman`` is the env's person model: it keeps the window and the LSTM state per episode
and steps once a tick (no re-running of the decoder over the window).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn

from comanip.artifacts.checkpoints import (
    CheckpointError,
    check_matches,
    identity,
    load_checkpoint,
    resolved,
)
from comanip.artifacts.keys import changed_fields, digest, section_key
from comanip.config import (
    KEY_UNLESS_DEFAULT,
    NOT_IN_KEY,
    USE_ONLY,
    USE_UNLESS_DEFAULT,
    ConfigError,
    key_unless,
    require,
    require_positive,
    schema,
    use_unless,
)

CHANNELS = ("F_h", "v", "G_H", "d2t")
ROLLOUT_GAINS = ("replay", "estimator")  # an adaptive trial's gain in the closed-loop fine-tuning
ROLLOUT_BATCHES = ("by_length", "shuffled")  # how its trials are grouped into batches
ROLLOUT_SUBJECT_BY = ("subject", "trial")  # whose level the subject term asks for
IDENTITY_TARGETS = ("level", "spread")  # what the identity search matches a subject on
RESTART_CHOICES = ("spread", "floors")  # which of human.restarts is kept (restart_choice)
SHAPE_KEYS = (
    "window",
    "channels",
    "kernel",
    "latent",
    "hidden",
    "condition_on_id",
    "condition_on_gain",
    "condition_on_zone",
    "subject_dim",
    "identity_near_zone",
)
# how near the zone the near-zone copy of a subject's vector acts (``human.identity_near_zone``):
# its weight exp(-(u / NEAR_ZONE)^2) of the zone condition u (``CVAE.zone``: d2t in half zone
# widths, log-compressed) is 1/3 where the last tenth of an ID 6 reach begins, under 0.04 at
# its start
NEAR_ZONE = 3.0


class Encoder(nn.Module):
    """``[..., window, 4]`` (normalized) -> (mu, log var), each ``[..., latent]``."""

    def __init__(self, window: int, channels: list[int], kernel: int, latent: int):
        super().__init__()
        layers: list[nn.Module] = []
        width, length = len(CHANNELS), window
        for c in channels:
            layers += [nn.Conv1d(width, c, kernel, stride=2), nn.LeakyReLU(0.01)]
            width, length = c, (length - kernel) // 2 + 1
        if length < 1:
            raise ValueError(f"human.window={window} is too short for {len(channels)} convolutions")
        self.conv = nn.Sequential(*layers)
        self.head = nn.Linear(width * length, 2 * latent)

    def forward(self, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        lead = window.shape[:-2]
        # [B, 4, window], contiguous: the convolution runs ~30 % faster on it (same values)
        x = window.reshape(-1, *window.shape[-2:]).transpose(1, 2).contiguous()
        return self._head(self.conv(x).flatten(1), lead)

    def _head(self, h: torch.Tensor, lead: torch.Size) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = self.head(h).chunk(2, dim=-1)
        return mu.reshape(*lead, -1), logvar.clamp(-10, 5).reshape(*lead, -1)

    # A window that moves on by one tick a call (the simulated person) need not be convolved
    # whole each tick: each layer's convolution at stride 1 (dilated by the strides below it)
    # holds every column the strided one will ever read, shifted by one a tick; the strided
    # output is every 2^(j+1)-th of them. So a tick computes one new column per layer. A layer
    # below the last keeps only the columns the next one still reads; the last keeps its
    # columns in groups by age modulo its output stride, so that a tick renames the groups
    # and copies one of them instead of moving every column along.
    def _layers(self) -> list[tuple[nn.Conv1d, float, int]]:
        """(convolution, leaky slope, dilation at stride 1) per layer."""
        convs = [m for m in self.conv if isinstance(m, nn.Conv1d)]
        slopes = [m.negative_slope for m in self.conv if isinstance(m, nn.LeakyReLU)]
        return [(c, a, 2**j) for j, (c, a) in enumerate(zip(convs, slopes, strict=True))]

    def columns(self, window: torch.Tensor) -> list[torch.Tensor]:
        """Normalized ``[B, window, 4]`` -> the moving state (``advance``): each lower layer's
        kept stride-1 columns ``[B, n, c]`` (oldest first), then the last layer's groups."""
        x, out = window.transpose(1, 2), []
        layers = self._layers()
        for conv, slope, d in layers:
            x = nn.functional.leaky_relu(
                nn.functional.conv1d(x, conv.weight, conv.bias, dilation=d), slope)
            out.append(x[..., -((conv.kernel_size[0] - 1) * 2 * d + 1) :].transpose(1, 2))
        last = x.transpose(1, 2)  # [B, L, c], oldest first
        stride, length = 2 * layers[-1][2], last.shape[1]
        ages = length - 1 - torch.arange(length)
        groups = [last[:, ages % stride == g].contiguous() for g in range(stride)]
        return out[:-1] + groups

    def advance(self, state: list[torch.Tensor], newest: torch.Tensor) -> list[torch.Tensor]:
        """The state (``columns``) after the window moved on by one tick; ``newest``: the
        window's last ``kernel`` rows (normalized, ``[B, kernel, 4]``)."""
        layers = self._layers()
        x, out = newest, []
        for (conv, slope, d), old in zip(layers[:-1], state, strict=False):
            new = torch.cat((old[:, 1:], self._column(conv, slope, x)[:, None]), 1)
            out.append(new)
            x = new[:, :: 2 * d]  # what the next layer reads
        conv, slope, d = layers[-1]
        groups = state[len(layers) - 1 :]
        col = self._column(conv, slope, x)
        # ages + 1: group g becomes g + 1; the new column joins the oldest group's as age 0;
        # the column reaching age L leaves the group it is in
        aged = [torch.cat((groups[-1], col[:, None]), 1), *groups[:-1]]
        length = sum(g.shape[1] for g in groups)
        drop = length % len(groups)
        aged[drop] = aged[drop][:, 1:].contiguous()
        return out + aged

    @staticmethod
    def _column(conv: nn.Conv1d, slope: float, x: torch.Tensor) -> torch.Tensor:
        """One stride-1 output column of ``conv`` from the ``kernel`` inputs ``x`` [B, k, c]."""
        return nn.functional.leaky_relu(
            torch.einsum("bkc,ock->bo", x, conv.weight) + conv.bias, slope)

    def from_columns(self, state: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, log var) of the window whose moving state this is (= ``forward`` of it)."""
        groups = state[len(self._layers()) - 1 :]
        length = sum(g.shape[1] for g in groups)
        read = groups[(length - 1) % len(groups)]  # the columns at positions 0, S, 2S, ...
        used = self.head.in_features // read.shape[-1]
        return self._head(read[:, :used].transpose(1, 2).flatten(1), read.shape[:1])


class Decoder(nn.Module):
    """LSTM over [z, condition] -> next-tick force (normalized); whole sequences or one step.

    The condition is d2t (the thesis) and, with ``condition_on_id``, the task's ID, so one
    model serves both zone widths (the thesis does not say how it told them apart); with
    ``condition_on_gain``, the gain the person last felt, so the force level can follow it
    (through the encoder's window alone the person under-pushes at low gains, see README);
    with ``condition_on_zone``, d2t in half zone widths (``CVAE.zone``).
    """

    def __init__(self, latent: int, hidden: int, n_condition: int = 1):
        super().__init__()
        self.latent = latent
        self.lstm = nn.LSTM(latent + n_condition, hidden, batch_first=True)
        self.out = nn.Linear(hidden, 1)
        # the LSTM's own parameters (the same tensors: loading or training changes them in
        # place) for ``cell``, which must not touch the module: Dynamo refuses an nn.LSTM
        m = self.lstm
        self._cell_weights = (m.weight_ih_l0, m.bias_ih_l0, m.weight_hh_l0, m.bias_hh_l0)

    def forward(self, z: torch.Tensor, condition: torch.Tensor, state=None):
        """``z`` [B, T, latent], ``condition`` [B, T, n] -> force [B, T], (h, c)."""
        x = torch.cat((z, condition), -1)
        if torch.compiler.is_compiling() and x.shape[1] == 1 and state is not None:
            y, state = self.cell(x, state)  # Dynamo cannot trace nn.LSTM (a compiled tick)
        else:
            y, state = self.lstm(x, state)
        return self.out(y)[..., 0], state

    def cell(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
        """One step of ``self.lstm`` written out (its gates in PyTorch's order i, f, g, o):
        ``x`` [B, 1, in], ``state`` ([1, B, H], [1, B, H]); the same function as the module,
        equal to float rounding."""
        h, c = state
        w_ih, b_ih, w_hh, b_hh = self._cell_weights
        # one product of [x, h, 1] with [W_ih, W_hh, b]: two products, or a bias added, would
        # copy the [B, 4H] gates once more each (Inductor's addmm writes into a copy of its
        # addend, the slowest op of a compiled C-VAE tick when it was there)
        w = torch.cat((w_ih, w_hh, (b_ih + b_hh)[:, None]), 1)
        gates = torch.cat((x[:, 0], h[0], torch.ones_like(h[0][:, :1])), -1) @ w.T
        i, f, g, o = gates.chunk(4, -1)
        c1 = _sigmoid(f) * c[0] + _sigmoid(i) * _tanh(g)
        h1 = _sigmoid(o) * _tanh(c1)
        return h1[:, None], (h1[None], c1[None])


# The LSTM cell's activations through exp: Inductor's CPU kernels for sigmoid and tanh run
# ~5x slower than its exp (measured on this project's machine), and these are the same
# functions to float rounding (they saturate to the right limits: exp overflows to inf).
def _sigmoid(x: torch.Tensor) -> torch.Tensor:
    return 1.0 / (1.0 + torch.exp(-x))


def _tanh(x: torch.Tensor) -> torch.Tensor:
    return 1.0 - 2.0 / (torch.exp(2.0 * x) + 1.0)


class CVAE(nn.Module):
    """Encoder + decoder + the normalizer of the four channels (buffers)."""

    def __init__(self, window: int, channels: list[int], kernel: int, latent: int, hidden: int,
                 condition_on_id: bool = True, condition_on_gain: bool = False,
                 n_subjects: int = 0, subject_dim: int = 0,
                 subject_init: float = 0.1, condition_on_zone: bool = False,
                 subject_latent: bool = False, identity_near_zone: bool = False):  # fmt: skip
        super().__init__()
        if subject_dim and n_subjects < 1:
            raise ValueError(f"subject_dim={subject_dim} needs the subjects' count, "
                             f"got {n_subjects}")  # fmt: skip
        if identity_near_zone and not (subject_dim and condition_on_zone):
            raise ValueError("identity_near_zone needs subject identity (subject_dim > 0) and "
                             "condition_on_zone")  # fmt: skip
        self.window = window
        self.condition_on_id = condition_on_id
        self.condition_on_gain = condition_on_gain
        self.condition_on_zone = condition_on_zone
        self.identity_near_zone = identity_near_zone
        self.encoder = Encoder(window, channels, kernel, latent)
        n_condition = (1 + int(condition_on_id) + int(condition_on_gain) + int(condition_on_zone)
                       + subject_dim * (1 + int(identity_near_zone)))  # fmt: skip
        if condition_on_zone:  # the task's D (set by the fit): the zone's width from the ID
            self.register_buffer("task_D", torch.ones(()))
        self.decoder = Decoder(latent, hidden, n_condition)
        # subject identity (docs/models.md): one learned vector per training subject, part of
        # the decoder's condition, drawn at sd ``subject_init`` (small: the fit begins at the
        # average person; at the other conditions' scale: the decoder sees them from the start)
        self.subjects = nn.Embedding(n_subjects, subject_dim) if subject_dim else None
        if self.subjects is not None:
            nn.init.normal_(self.subjects.weight, std=subject_init)
        # ... and with ``human.identity_latent`` each subject's offset of the latent (not
        # fitted: the identity search places it; zero, the fitted person, until then)
        self.latents = None
        if subject_latent and self.subjects is not None:
            self.latents = nn.Embedding(n_subjects, latent)
            nn.init.zeros_(self.latents.weight)
        self.register_buffer("mean", torch.zeros(len(CHANNELS)))
        self.register_buffer("std", torch.ones(len(CHANNELS)))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``[..., window, 4]`` raw -> normalized. Over the flattened window with the
        statistics tiled: the same values as broadcasting over the last axis of 4, at a
        quarter of the time (the person runs it every tick)."""
        ticks = x.shape[-2]
        flat = x.reshape(*x.shape[:-2], -1)
        return ((flat - self.mean.repeat(ticks)) / self.std.repeat(ticks)).reshape(x.shape)

    def force(self, y: torch.Tensor) -> torch.Tensor:
        """Normalized decoder output -> N."""
        return y * self.std[0] + self.mean[0]

    def condition(self, d2t: torch.Tensor, fitts_id: torch.Tensor, gain: torch.Tensor,
                  person: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        """Decoder condition ``[..., n]`` from raw d2t, ID (broadcast), gain and, with subject
        identity, the person's vector ``[B, subject_dim]`` (broadcast over time)."""
        parts = [((d2t - self.mean[3]) / self.std[3])[..., None]]
        if self.condition_on_id:
            parts.append((fitts_id - 5.0).expand_as(d2t)[..., None])
        if self.condition_on_gain:
            parts.append(((gain - self.mean[2]) / self.std[2])[..., None])
        if self.condition_on_zone:
            zone = self.zone(d2t, fitts_id)
            parts.append(zone[..., None])
        if self.subjects is not None:
            ones = (1,) * (d2t.dim() - 1)
            parts.append(person.reshape(len(person), *ones, -1).expand(*d2t.shape, -1))
            if self.identity_near_zone:  # the vector again, fading away from the zone
                parts.append(parts[-1] * torch.exp(-((zone / NEAR_ZONE) ** 2))[..., None])
        return torch.cat(parts, -1)

    def zone(self, d2t: torch.Tensor, fitts_id: torch.Tensor) -> torch.Tensor:
        """d2t in half zone widths, log-compressed far away: asinh(2 d2t / W(ID)). Normalized
        by the reach, d2t resolves the zone poorly (at ID 6 its half-width is 0.04 sd of d2t)
        and the learned person may rest just past it, pushing nothing; in these units the
        zone's edge is at +-0.88 whatever the ID."""
        per_width = (torch.exp2(fitts_id) - 1.0).expand_as(d2t) / self.task_D
        return torch.asinh(2.0 * d2t * per_width)

    def person(self, subject: torch.Tensor | None) -> torch.Tensor | None:
        """The learned vectors of training subjects (indices); None without identity."""
        return None if self.subjects is None else self.subjects(subject)

    def identity(self) -> torch.Tensor | None:
        """Each training subject's identity [S, subject_dim (+ latent)]: its vector and, with
        latent offsets (``human.identity_latent``), its offset; None without identity."""
        if self.subjects is None:
            return None
        parts = [self.subjects.weight] + ([] if self.latents is None else [self.latents.weight])
        return torch.cat(parts, 1).detach().clone()

    def set_identity(self, rows: torch.Tensor) -> None:
        """The training subjects' identities (rows as ``identity``) written into the model."""
        dim = self.subjects.embedding_dim
        with torch.no_grad():
            self.subjects.weight.copy_(rows[:, :dim])
            if self.latents is not None:
                self.latents.weight.copy_(rows[:, dim:])

    def split(self, rows: torch.Tensor | None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Identity rows -> (the decoder's vectors, the latent offsets or None)."""
        if rows is None or self.latents is None:
            return rows, None
        dim = self.subjects.embedding_dim
        return rows[:, :dim], rows[:, dim:]

    def forward(self, windows: torch.Tensor, d2t: torch.Tensor, fitts_id: torch.Tensor,
                noise: torch.Tensor | None = None, person: torch.Tensor | None = None,
                gain_rate: float = 1.0):  # fmt: skip
        """Teacher-forced run over whole sequences.

        ``windows`` [B, T, window, 4] raw, ``d2t`` [B, T] raw, ``fitts_id`` [B, 1] -> (force
        [B, T] normalized, mu, logvar). ``noise`` draws z = mu + sigma noise; None uses mu.
        ``person`` [B, subject_dim]: whose trials they are (with subject identity).
        ``gain_rate``: the perceived gain's per-tick rate (``perceived``; 1: the gain itself).
        """
        mu, logvar = self.encoder(self.normalize(windows))
        z = mu if noise is None else mu + torch.exp(0.5 * logvar) * noise
        gain = perceived(windows[..., -1, 2], gain_rate)
        y, _ = self.decoder(z, self.condition(d2t, fitts_id, gain, person))
        return y, mu, logvar


# The gain the person feels (ours, docs/models.md): a first-order lag of the gain, as people
# notice a change of the robot's dynamics over a few hundred ms, not within a tick. In a
# fixed-gain trial it is the gain itself, so the fixed-gain data cannot tell its time constant
# (``human.gain_tau``); under adaptive gains it decides whether a gain that drops while the
# person brakes is felt at once (and pushed against, as at a low gain) or after the cart slowed.
def gain_rate(gain_tau: float, dt: float) -> float:
    """Per-tick rate of the perceived gain for a time constant ``gain_tau`` s (0: none)."""
    return 1.0 if gain_tau <= 0 else min(1.0, dt / gain_tau)


def perceive(seen: torch.Tensor, gain: torch.Tensor, rate: float) -> torch.Tensor:
    """One tick of the perceived gain: ``seen`` moves toward ``gain`` by ``rate``."""
    return gain if rate >= 1.0 else seen + rate * (gain - seen)


def perceived(gains: torch.Tensor, rate: float) -> torch.Tensor:
    """The perceived gain along a sequence ``[B, T]`` from its first value (at rest before the
    trial, as the simulated person's ``reset``)."""
    if rate >= 1.0:
        return gains
    seen, out = gains[:, 0], []
    for t in range(gains.shape[1]):
        seen = perceive(seen, gains[:, t], rate)
        out.append(seen)
    return torch.stack(out, 1)


def step(model: CVAE, window, h, c, latest, d2t, fitts_id, noise_scale, eps, person=None,
         gain=None, shift=None):  # fmt: skip
    """One tick of the person, functionally (usable with gradients): push ``latest`` [B, 4]
    into ``window``, encode, draw z, advance the LSTM; returns (force N, window, h, c).
    ``gain``: the gain it conditions on (the perceived one; None: ``latest``'s); ``shift``:
    the person's latent offset this tick (``latent_shift``; None: none)."""
    window = push(window, latest)
    mu, _ = model.encoder(model.normalize(window))
    F, h, c = decode(model, mu, h, c, latest, d2t, fitts_id, noise_scale, eps, person, gain,
                     shift)  # fmt: skip
    return F, window, h, c


def push(window: torch.Tensor, latest: torch.Tensor) -> torch.Tensor:
    """``window`` [B, T, 4] moved on by one tick: ``latest`` [B, 4] is its newest row."""
    return torch.cat((window[:, 1:], latest[:, None]), 1)


def decode(model: CVAE, mu, h, c, latest, d2t, fitts_id, noise_scale, eps, person=None,
           gain=None, shift=None):  # fmt: skip
    """The tick's latent (``mu`` of the window, moved by ``shift``, drawn around with ``eps``)
    -> (force N, h, c)."""
    mu = mu if shift is None else mu + shift
    z = mu if eps is None else mu + noise_scale[:, None] * eps
    cond = model.condition(d2t, fitts_id, latest[:, 2] if gain is None else gain, person)
    y, (h, c) = model.decoder(z[:, None], cond[:, None], (h, c))
    return model.force(y[:, 0]), h, c


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, sigma^2) || N(0, 1)) summed over the latent, per sample."""
    return 0.5 * (mu * mu + logvar.exp() - 1.0 - logvar).sum(-1)


def xi(d2t: torch.Tensor, xi_0: float, lam: float) -> torch.Tensor:
    """Latent noise scale of simulation: largest far from the target, 0 at it."""
    return xi_0 * fade(d2t, lam)


def fade(d2t: torch.Tensor, lam: float) -> torch.Tensor:
    """1 far from the target, 0 at it: how much of the latent's noise (and of a person's
    latent offset) a tick keeps, so that near the target every person is the encoder's mu
    and parks as the fit taught it."""
    return 1.0 - torch.exp(-d2t.abs() / lam)


def latent_shift(offset: torch.Tensor | None, d2t: torch.Tensor, lam: float):
    """The person's latent offset [B, latent] this tick, faded as the noise (``fade``)."""
    return None if offset is None else fade(d2t, lam)[:, None] * offset


# --------------------------------------------------------------------------- in the env
class _Normalized(nn.Module):
    def __init__(self, model: CVAE):
        super().__init__()
        self.model = model

    def forward(self, window: torch.Tensor):
        return self.model.encoder(self.model.normalize(window))


def encoder_module(model: CVAE) -> TensorDictModule:
    """The encoder as a TensorDict module: raw ``cvae_window`` -> ``mu``, ``logvar``."""
    return TensorDictModule(_Normalized(model), in_keys=["cvae_window"], out_keys=["mu", "logvar"])


class _Sequence(nn.Module):
    def __init__(self, model: CVAE):
        super().__init__()
        self.model = model

    def forward(self, z: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        return self.model.decoder(z, condition)[0]


def decoder_module(model: CVAE) -> TensorDictModule:
    """The decoder as a TensorDict module over whole sequences (from a zero LSTM state):
    ``z`` and the normalized ``condition`` -> normalized ``F_h_next``."""
    return TensorDictModule(_Sequence(model), in_keys=["z", "condition"], out_keys=["F_h_next"])


class CVAEHuman(TensorDictModuleBase):
    """The learned person for a whole batch, one tick per call (LSTM state carried).

    Reads ``x``, ``v``, ``G_H`` (the cart and gain after the last tick) and the state under
    ``"human"``; writes ``F_h`` for this tick (the :class:`comanip.humans.base.Person` interface).
    """

    in_keys = ["x", "v", "G_H", "F_h", "human"]
    out_keys = ["F_h", "human"]

    def __init__(self, model: CVAE, D: float, xi_0: float, xi_lambda: float, force_limit: float,
                 people: torch.Tensor | None = None, incremental: bool = False,
                 gain_rate: float = 1.0):  # fmt: skip
        super().__init__()
        self.gain_rate = gain_rate  # the perceived gain's (``perceive``); 1: the gain itself
        # incremental: the encoder's columns kept and moved on a tick (``Encoder.advance``),
        # not the window convolved whole: equal to float rounding, ~10x less work a tick; the
        # compiled tick's choice (the eager tick keeps the exact arithmetic of its hashes)
        self.incremental = incremental
        self.kernel = model.encoder._layers()[0][0].kernel_size[0]
        rest = torch.zeros(1, model.window, len(CHANNELS))
        self.moving_shapes = [col.shape[1:] for col in model.encoder.columns(rest)]
        self.model = model.eval()
        self.D = D
        self.xi_0, self.xi_lambda = xi_0, xi_lambda
        self.force_limit = force_limit
        self.hidden = model.decoder.lstm.hidden_size
        # the people it can be: rows of ``people`` (subject identity, see ``people``), else one
        # (stochastic) average person (comanip.humans.base.Person)
        self.people = people
        self.n_subjects = 1 if people is None else len(people)
        self.noise_dims = model.decoder.latent  # the latent draw of a tick

    def initial_state(self, batch: int) -> TensorDict:
        kept = self.kernel if self.incremental else self.model.window
        state = {
            "window": torch.zeros(batch, kept, len(CHANNELS)),
            "h": torch.zeros(batch, self.hidden),
            "c": torch.zeros(batch, self.hidden),
            "G_prev": torch.ones(batch),  # the gain of the last tick (the window's latest)
            "id": torch.full((batch,), 6.0),
        }
        if self.gain_rate < 1.0:  # the gain as the person feels it (``perceive``)
            state["G_seen"] = torch.ones(batch)
        if self.people is not None:
            state["person"] = self.people[torch.zeros(batch, dtype=torch.long)]
        if self.incremental:
            for j, shape in enumerate(self.moving_shapes):
                state[f"columns{j}"] = torch.zeros(batch, *shape)
        return TensorDict(state, batch_size=[batch])

    def reset(self, state, mask, subject, fitts_id, G_H0, gen, x0) -> None:
        if not bool(mask.any()):
            return
        rest = torch.zeros(int(mask.sum()), self.model.window, len(CHANNELS))
        rest[..., 2] = G_H0[:, None]  # the cart at rest where it starts, this trial's gain
        rest[..., 3] = (self.D - x0)[:, None]
        state["window"][mask] = rest[:, -state["window"].shape[1] :]
        state["h"][mask] = 0.0
        state["c"][mask] = 0.0
        state["G_prev"][mask] = G_H0
        if self.gain_rate < 1.0:
            state["G_seen"][mask] = G_H0
        state["id"][mask] = fitts_id.float()
        if self.people is not None:
            state["person"][mask] = self.people[subject]
        if self.incremental:
            for j, col in enumerate(self.model.encoder.columns(self.model.normalize(rest))):
                state[f"columns{j}"][mask] = col

    @torch.no_grad()
    def forward(self, td: TensorDictBase, gen: torch.Generator | None = None,
                noise: torch.Tensor | None = None) -> TensorDictBase:  # fmt: skip
        """``noise``: this tick's ``[latent, N]`` draws from the env (a compiled tick)."""
        s = td["human"]
        d2t = self.D - td["x"]
        # the window's newest row is the last completed tick: its force, velocity, gain, d2t
        latest = torch.stack((td["F_h"], td["v"], s["G_prev"], d2t), -1)
        s["G_prev"] = td["G_H"].clone()
        seen = None  # the gain itself (the window's latest), unless it is felt with a lag
        if self.gain_rate < 1.0:
            seen = s["G_seen"] = perceive(s["G_seen"], latest[:, 2], self.gain_rate)
        if noise is None:
            eps = torch.randn(len(d2t), self.model.decoder.latent, generator=gen)
        else:
            eps = noise.T
        person, offset = self.model.split(s.get("person"))
        args = (s["h"][None], s["c"][None], latest, d2t, s["id"],
                xi(d2t, self.xi_0, self.xi_lambda), eps, person, seen,
                latent_shift(offset, d2t, self.xi_lambda))  # fmt: skip
        if self.incremental:
            F, h, c = decode(self.model, self._encode(s, latest), *args)
        else:
            F, s["window"], h, c = step(self.model, s["window"], *args)
        s["h"], s["c"] = h[0], c[0]
        td["F_h"] = F.clamp(-self.force_limit, self.force_limit)
        return td

    def _encode(self, s: TensorDictBase, latest: torch.Tensor) -> torch.Tensor:
        """The incremental encoder: push ``latest`` into the window (its last ``kernel`` rows
        are all it keeps), advance the columns, return mu."""
        enc = self.model.encoder
        s["window"] = push(s["window"], latest)
        names = [f"columns{j}" for j in range(len(self.moving_shapes))]
        columns = enc.advance([s[n] for n in names], self.model.normalize(s["window"]))
        for n, col in zip(names, columns, strict=True):
            s[n] = col
        return enc.from_columns(columns)[0]


# --------------------------------------------------------------------------- checkpoints
def fit_settings(cfg: DictConfig) -> dict:
    """Everything about the C-VAE fit that changes the model (its key fields)."""
    return section_key(cfg, "human")


def under_estimator_gains(human: DictConfig) -> bool:
    """Does the fit simulate the panel under the estimator's gains (its adaptive trials, the
    identity search's adaptive cells, or its restarts judged on the floors)? Then the estimator
    is part of what it was fitted on."""
    searched = int(human.get("identity_steps", 0)) > 0 and bool(human.get("identity_adaptive"))
    judged = int(human.get("restarts", 0)) > 0 and human.get("restart_choice") == "floors"
    return int(human.get("adaptive_trials", 0)) > 0 or searched or judged


def cache_path(cfg: DictConfig, data_hash: str) -> Path:
    parts = {"data": data_hash, "fit": fit_settings(cfg)}
    if under_estimator_gains(cfg.human):  # its data also holds the panel under these gains
        parts["adaptive"] = adaptive_key(cfg)
        if float(cfg.human.gain_tau) > 0:  # ... whose changing gain it perceives with a lag
            parts["adaptive"]["gain_tau"] = float(cfg.human.gain_tau)
    if int(cfg.human.recovery_trials) > 0:  # ... and the panel from starts outside the zone
        parts["recovery"] = {k: section_key(cfg, k) for k in ("panel", "plant", "task", "source")}
        if shield := changed_fields(cfg, "safety"):  # their shield, when not the default
            parts["recovery"]["safety"] = shield
    if int(cfg.human.identity_steps) > 0:  # its subjects searched in simulation: on what
        parts["identity"] = {k: section_key(cfg, k) for k in ("panel", "plant", "task", "source")}
    if int(cfg.human.restarts) > 0 and cfg.human.restart_choice == "floors":
        parts["floors"] = floors_key(cfg)  # the restarts judged in simulation too
    key = digest(parts)
    return Path(cfg.paths.cache) / "human" / f"cvae-{key}.pt"


def floors_key(cfg: DictConfig) -> dict:
    """What decides the restarts' training-panel floors besides the fits and the estimator's
    gains (``adaptive_key``): how many episodes, on which seed, with which plant, task and
    faults, and how the person is used there (its scale, its subjects: the floors are judged
    as the person will be simulated)."""
    fidelity = {k: int(cfg.fidelity[k]) for k in ("episodes", "adaptive_episodes",
                                                  "recovery_episodes")}  # fmt: skip
    return {"fidelity": fidelity, "seed": int(cfg.seed), "use": section_key(cfg, "human", ("use",)),
            **{k: section_key(cfg, k) for k in ("plant", "task", "source", "faults")}}


def adaptive_key(cfg: DictConfig) -> dict:
    """What decides the adaptive-gain trials beside the store: the estimator that drives the
    gains (resolved: its content, wherever it lies), the panel, the schedule and the env's
    multipliers."""
    parts = {k: section_key(cfg, k) for k in ("panel", "schedule", "env", "safety")}
    parts["intent"] = identity(cfg.intent.checkpoint, "intent.checkpoint", "intent")
    return parts


def build(conf: dict, n_subjects: int = 0) -> CVAE:
    """The model of a fit's settings; ``n_subjects``: how many people its data has (used with
    ``subject_dim`` > 0)."""
    return CVAE(conf["window"], list(conf["channels"]), conf["kernel"], conf["latent"],
                conf["hidden"], bool(conf.get("condition_on_id", True)),
                bool(conf.get("condition_on_gain", False)), n_subjects,
                int(conf.get("subject_dim", 0)), float(conf.get("subject_init", 0.1)),
                bool(conf.get("condition_on_zone", False)),
                bool(conf.get("identity_latent", False)),
                bool(conf.get("identity_near_zone", False)))  # fmt: skip


def load_cvae(path: str | Path, cfg: DictConfig | None = None) -> tuple[CVAE, dict]:
    state, manifest = load_checkpoint(path, "human")
    conf = manifest["config"]
    if cfg is not None:  # a fit from before these fields were in every key: their old defaults
        old = {"subject_dim": 0, "condition_on_zone": False, "identity_near_zone": False}
        check_matches("human", {"config": {**old, **conf}},
                      {k: _plain(cfg.human[k]) for k in SHAPE_KEYS})  # fmt: skip
    try:
        model = build(conf, len(manifest.get("subjects", [])))
        model.load_state_dict(state)
    except (RuntimeError, ValueError) as err:
        raise CheckpointError(f"human checkpoint {path} does not fit its config: {err}") from None
    return model.eval(), manifest


def people(model: CVAE, subject: str, count: int, seed: int, scale: float = 1.0,
           within: bool = False) -> torch.Tensor | None:  # fmt: skip
    """The identity rows (``CVAE.identity``: a vector, with ``human.identity_latent`` and a
    latent offset) of the people the learned person is (``human.subject``): ``random``, new
    people drawn from a normal fitted to the training subjects' vectors (``count`` of them,
    seeded); ``panel``, the training subjects; ``K``, training subject K alone. ``scale``
    moves every vector away from the subjects' mean by that factor (``human.subject_scale``;
    0: each the average person); ``within`` keeps new people no farther from the mean (in the
    normal's own units) than the farthest training subject (``human.people_within_panel``).
    None for a model without subject identity (one average person), where only ``random``
    is accepted."""
    if model.subjects is None:
        if subject != "random":
            raise ConfigError("human.subject", f"'{subject}' needs a model fitted with subject "
                              "identity (human.subject_dim > 0)")  # fmt: skip
        return None
    learned = model.identity()  # (with latent offsets, drawn jointly with the vectors)
    if scale != 1.0:  # (at 1, the learned vectors bit for bit)
        learned = learned.mean(0) + scale * (learned - learned.mean(0))
    if subject == "panel":
        return learned
    if subject == "random":
        dim = learned.shape[1]  # one subject has no spread: its new people are that subject
        cov = torch.cov(learned.T).reshape(dim, -1) if len(learned) > 1 else torch.zeros(dim, dim)
        cov = cov + 1e-6 * torch.eye(dim)  # fewer subjects than dimensions: still valid
        L = torch.linalg.cholesky(cov)
        gen = torch.Generator().manual_seed(seed)
        draws = torch.randn(count, dim, generator=gen)
        if within:
            draws = _inside(draws, _radii(learned, L).max(), gen)
        return learned.mean(0) + draws @ L.T
    k = int(subject)
    if not 0 <= k < len(learned):
        raise ConfigError("human.subject", f"the model has subjects 0-{len(learned) - 1}, got {k}")
    return learned[k : k + 1]


def _radii(vectors: torch.Tensor, L: torch.Tensor) -> torch.Tensor:
    """Each vector's distance from their mean in the units of the normal ``L`` (Cholesky)."""
    centred = torch.linalg.solve_triangular(L, (vectors - vectors.mean(0)).T, upper=False)
    return centred.norm(dim=0)


def _inside(draws: torch.Tensor, radius: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Standard-normal ``draws`` with those beyond ``radius`` drawn again until inside (the
    same generator: seeded). A zero radius (one subject) keeps them: nothing to bound by."""
    if radius <= 0:
        return draws
    out = draws.clone()
    while (far := out.norm(dim=1) > radius).any():
        out[far] = torch.randn(int(far.sum()), out.shape[1], generator=gen)
    return out


def whom(model: CVAE, human: DictConfig) -> torch.Tensor | None:
    """``people`` as ``human.subject``, ``human.people`` and ``human.people_seed`` ask."""
    return people(model, str(human.subject), int(human.people), int(human.people_seed),
                  float(human.subject_scale), bool(human.people_within_panel))  # fmt: skip


def learned(cfg: DictConfig) -> bool:
    """Does the configured person use a fitted C-VAE (``human=cvae`` or a schema built on it,
    e.g. the population)? Then ``human.checkpoint`` is an artifact to resolve and key."""
    return issubclass(OmegaConf.get_type(cfg.human) or object, CVAEHumanConfig)


def cvae_part(human: DictConfig) -> DictConfig:
    """The C-VAE settings of a person built on it (the population's learned member), as a
    ``human=cvae`` section: the same fit key, so the same cached model."""
    fields = {k: human[k] for k in CVAEHumanConfig.__dataclass_fields__ if k != "kind"}
    return OmegaConf.merge(OmegaConf.structured(CVAEHumanConfig), fields)


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


# --------------------------------------------------------------------------- schema
@schema("human", "cvae")
@dataclass
class CVAEHumanConfig:
    """The learned person (thesis section 2.4): C-VAE with a conv encoder and LSTM decoder."""

    kind: str = field(default="cvae", metadata=NOT_IN_KEY)
    # auto: the cache (fitted on demand on the fixed-gain trials)
    checkpoint: str = field(default="auto", metadata=NOT_IN_KEY)
    window: int = 40  # ticks of (F_h, v, G_H, d2t) the encoder reads
    channels: list[int] = field(default_factory=lambda: [8, 16])  # 1-D conv layers, stride 2
    kernel: int = 5
    latent: int = 8
    hidden: int = 32  # LSTM
    condition_on_id: bool = True  # the decoder also sees the task's ID (besides d2t)
    condition_on_gain: bool = True  # ... and the gain G_H it last felt
    # ... and d2t in half zone widths (ours, docs/models.md): where the zone's edge is (in
    # every key: its default changed, and a model without it is another person)
    condition_on_zone: bool = True
    # subject identity (ours, docs/models.md): a learned vector of this size per training
    # subject in the decoder's condition; 0: one average person, as in the thesis. This and
    # the settings marked with key_unless below changed defaults together (docs/results.md):
    # at their old values the key leaves them out, so the person cached before keeps its key
    subject_dim: int = field(default=2, metadata=key_unless(0))
    # sd of their start: the other conditions' scale
    subject_init: float = field(default=1.0, metadata=key_unless(0.1))
    # the vector also read a second time, weighted by nearness to the zone (ours,
    # docs/models.md): a path by which a subject's approach can differ from its transport
    identity_near_zone: bool = field(default=False, metadata=KEY_UNLESS_DEFAULT)
    # whom it simulates with identity: random (new people from the subjects' spread), panel
    # (the training subjects) or K (subject K alone)
    subject: str = field(default="random", metadata=USE_UNLESS_DEFAULT)
    people: int = field(default=50, metadata=USE_UNLESS_DEFAULT)  # new people 'random' draws
    people_seed: int = field(default=0, metadata=USE_UNLESS_DEFAULT)
    # how far each simulated person is from the average one, in multiples of the learned
    # vectors' spread (ours, docs/models.md): 1, as fitted; calibrated as xi_0 is, it makes
    # the training subjects simulated as far apart as the panel's (docs/results.md); 0:
    # everyone the average person
    subject_scale: float = field(default=1.0, metadata=use_unless(1.0))
    # new people ('random') no farther from the average person than the farthest training
    # subject (ours, docs/models.md): the model is checked on its subjects, not beyond them
    people_within_panel: bool = field(default=False, metadata=use_unless(False))
    kl_weight: float = 0.01  # on normalized force; 1 (Eq. 2.8 read literally) collapses z
    force_input_noise: float = 0.5  # sd added to the encoder's force channel in training
    slow_weight: float = 1.0  # loss weight of ticks with |v| < 0.03 m/s (parking) vs moving
    # closed-loop fine-tuning after teacher forcing: the person drives the plant itself
    rollout_epochs: int = 10
    rollout_batch: int = 64
    rollout_lr: float = 0.0005
    rollout_hold: float = 1.0  # s after a trial's end the cart must stay where it parked
    rollout_force_weight: float = 1.0  # force error vs position error in the rollout loss
    rollout_velocity_weight: float = 1.0  # velocity error (per 0.1 m/s) vs position error
    # an adaptive trial's gain in that loop (ours, docs/models.md): replay (the recorded gain,
    # tick by tick) or estimator (made again from the simulated cart by the estimator, the
    # schedule with the trial's multipliers and the shield, as in the env)
    rollout_gain: str = field(default="estimator", metadata=key_unless("replay"))
    # the force's tick-to-tick RMS change against the record's (ours, docs/models.md): the
    # regression loss alone makes the person smoother than the data; 0: off
    rollout_roughness_weight: float = field(default=1.0, metadata=key_unless(0.0))
    # each subject's mean |F| and cart position over its trials against its records' (ours,
    # docs/models.md): the subjects' own levels, which the per-tick losses blur; 0: off
    rollout_subject_weight: float = field(default=0.0, metadata=KEY_UNLESS_DEFAULT)
    # what that term averages over: subject (all of a subject's trials in the batch: one
    # level whatever the gain) or trial (each trial against its own record: the subject's
    # level in each cell, which the between-subject floor compares)
    rollout_subject_by: str = field(default="subject", metadata=KEY_UNLESS_DEFAULT)
    # each trial's effort (the work sum |F v| dt) against its record's, relative (ours,
    # docs/models.md): the per-tick losses leave the force-for-time trade free; 0: off
    rollout_effort_weight: float = field(default=0.0, metadata=KEY_UNLESS_DEFAULT)
    # its batches (ours, docs/models.md): by_length (trials of like length: little padding) or
    # shuffled (drawn at random each epoch): a subject's mean over trials picked by their
    # length is not its mean, so the subject term above wants shuffled
    rollout_batches: str = field(default="by_length", metadata=KEY_UNLESS_DEFAULT)
    # identity calibration after the closed loop (ours, docs/models.md): the decoder frozen,
    # each training subject's vector searched so that its simulated trial means at the fixed
    # gains match its own training trials' (comanip.stages.identity); steps, 0: off
    identity_steps: int = field(default=0, metadata=KEY_UNLESS_DEFAULT)
    identity_candidates: int = field(default=12, metadata=KEY_UNLESS_DEFAULT)  # a subject's, a step
    identity_episodes: int = field(default=8, metadata=KEY_UNLESS_DEFAULT)  # a candidate's, a cell
    # ... also against each subject under the estimator's gains (ANN-only, random multipliers):
    # the fixed-gain cells alone leave the people free where layer two acts
    identity_adaptive: bool = field(default=True, metadata=KEY_UNLESS_DEFAULT)
    # ... what each subject is matched on: level (its own means) or spread (its means less the
    # panel's, added to the model's own: the people spread as the panel's around the level the
    # fit gave them, which the search then leaves where it was)
    identity_target: str = field(default="level", metadata=KEY_UNLESS_DEFAULT)
    # ... and each subject's offset of the latent searched with its vector (``CVAE.latents``,
    # faded as the latent noise so every person still parks): the decoder was taught to follow
    # the latent across trials far more than the subject vector, and under the vector alone the
    # people differ too little at G_max (docs/results.md)
    identity_latent: bool = field(default=False, metadata=KEY_UNLESS_DEFAULT)
    # ... and at the fixed gains also each subject's completion time (an episode that never
    # parks counts the whole time limit): the other measures end at the zone's edge, and a
    # search that spreads the people can leave some of them short of parking (docs/results.md)
    identity_parking: bool = field(default=False, metadata=KEY_UNLESS_DEFAULT)
    # ... and, this many times, how far the subjects' spread per cell is from the panel's
    # (squared log ratio of the sds, summed over the cells): matching each subject's own means
    # leaves the spread to how their misses add up, and the decoder can compress a cell's
    # people in one direction (docs/results.md, session 28); 0: off
    identity_spread_weight: float = field(default=0.0, metadata=KEY_UNLESS_DEFAULT)
    # ... each subject's candidates simulated on the same draws of the person (common random
    # numbers; the subjects on draws of their own): the search then ranks a subject's
    # candidates by their vectors rather than by their episodes' luck, and simulates a step in
    # one batch (docs/results.md, session 35)
    identity_common_noise: bool = field(default=False, metadata=KEY_UNLESS_DEFAULT)
    # ... then this many rounds of: the decoder fine-tuned in closed loop with the searched
    # identities frozen (``identity_round_epochs``), and the search continued from them
    # (``identity_round_steps`` at ``identity_round_episodes``). The search alone moves the
    # people along directions the decoder never saw a subject at; trained there, the decoder
    # trades effort for speed across subjects nearer the data's rate, with a rougher force
    # under the estimator's gains (docs/results.md, session 33); 0: off
    identity_rounds: int = field(default=0, metadata=KEY_UNLESS_DEFAULT)
    identity_round_epochs: int = field(default=4, metadata=KEY_UNLESS_DEFAULT)
    identity_round_steps: int = field(default=8, metadata=KEY_UNLESS_DEFAULT)
    identity_round_episodes: int = field(default=16, metadata=KEY_UNLESS_DEFAULT)
    # ... the round's closed loop at this roughness weight (unset: ``rollout_roughness_weight``):
    # trained where the search put the people, the decoder roughens its force under the
    # estimator's gains at the fit's weight of 1 and smooths it below the data's at 0
    identity_round_roughness_weight: float | None = field(default=None,
                                                          metadata=KEY_UNLESS_DEFAULT)
    # ... and after the round's search, as many steps again at this spread weight (0: none):
    # the decoder trained there can place the people the harder pull asks for
    # (docs/results.md, sessions 33-34)
    identity_round_spread_weight: float = field(default=0.0, metadata=KEY_UNLESS_DEFAULT)
    # ... and this many more fits of the whole person, restart k at fit seed ``fit_seed + k *
    # restart_stride`` (each cached as the plain fit at that seed is), the one whose last search
    # left the training subjects' spread nearest the panel's kept (``restart_gap``): which cells
    # a fit misses is set by its decoder before the search starts (docs/results.md, sessions
    # 36-37); 0: the fit alone
    restarts: int = field(default=0, metadata=KEY_UNLESS_DEFAULT)
    restart_stride: int = field(default=1000, metadata=KEY_UNLESS_DEFAULT)
    # ... which restart is kept: ``spread``, the least gap alone; ``floors``, first those that
    # meet the fidelity floors on the training panel (fixed gains, adaptive gains, recovery:
    # ``training_floors``, the report's training-panel part), then the least gap; the gap
    # does not see those floors (docs/results.md, session 43)
    restart_choice: str = field(default="spread", metadata=KEY_UNLESS_DEFAULT)
    # adaptive-gain trials added to the fixed-gain data (ours, docs/models.md): each subject of
    # the store's panel this many times per ID under ANN-only and under random multipliers
    # (the estimator's gains, which layer two acts on); 0: the fixed-gain protocol alone
    adaptive_trials: int = field(default=20, metadata=key_unless(0))
    # recovery trials added to the data (ours, docs/models.md): each subject of the store's
    # panel this many times per ID from a cart at rest outside the zone (short of it or past
    # it), under the fixed gains in turn: the correction from rest the protocol seldom shows
    # (0: the protocol alone; in every key, as condition_on_zone)
    recovery_trials: int = 10
    # latent noise far from the target, in latent standard units. 0.6 is calibrated: the
    # spread of F_ave across simulated episodes of one condition matches the spread across
    # one subject's trials (docs/results.md; 0.2 for the thesis' conditions alone); 1 (the
    # prior's scale) drives the decoder off its posterior and it under-pushes at low gains
    xi_0: float = field(default=0.6, metadata=USE_ONLY)
    # m: the noise shrinks as exp(-|d2t| / lambda) near the target
    xi_lambda: float = field(default=0.05, metadata=USE_ONLY)
    # s, the time constant of the gain the person feels (``perceive``, docs/models.md); 0: the
    # gain of the last tick, as before. Fixed-gain trials cannot tell it (their gain is
    # constant), so it is not fitted; with adaptive-gain trials it shapes the fit and keys it.
    # In an agent's key only when set (the agents trained before it existed stay valid)
    gain_tau: float = field(default=0.0, metadata=USE_UNLESS_DEFAULT)
    # N, a physical bound on what the model may output
    force_limit: float = field(default=150.0, metadata=USE_ONLY)
    lr: float = 0.001
    batch: int = 64  # trials per gradient step
    epochs: int = 25
    patience: int = 20
    train_fraction: float = 0.8  # by trial; the rest is the validation set
    fit_seed: int = 0

    def validate(self) -> None:
        require(self.kind == "cvae", "kind", "must be 'cvae' for this schema")
        require(self.window >= 8, "window", "must be >= 8")
        require(len(self.channels) >= 1 and min(self.channels) >= 1, "channels", "sizes >= 1")
        require_positive(self, "kernel", "latent", "hidden", "lr", "batch", "epochs", "force_limit")
        require(self.kl_weight >= 0, "kl_weight", "must be >= 0")
        require(self.force_input_noise >= 0, "force_input_noise", "must be >= 0")
        require(self.rollout_epochs >= 0, "rollout_epochs", "must be >= 0")
        require(self.adaptive_trials >= 0, "adaptive_trials", "must be >= 0")
        require(self.rollout_gain in ROLLOUT_GAINS, "rollout_gain",
                f"one of {', '.join(ROLLOUT_GAINS)}, got '{self.rollout_gain}'")
        require(self.rollout_gain == "replay" or self.adaptive_trials > 0, "rollout_gain",
                "estimator makes the adaptive trials' gains again: needs human.adaptive_trials "
                "> 0 (a fixed-gain trial keeps its gain)")  # fmt: skip
        require(self.rollout_batches in ROLLOUT_BATCHES, "rollout_batches",
                f"one of {', '.join(ROLLOUT_BATCHES)}, got '{self.rollout_batches}'")
        require(self.recovery_trials >= 0, "recovery_trials", "must be >= 0")
        require(self.rollout_roughness_weight >= 0, "rollout_roughness_weight", "must be >= 0")
        require(self.rollout_subject_weight >= 0, "rollout_subject_weight", "must be >= 0")
        require(self.rollout_effort_weight >= 0, "rollout_effort_weight", "must be >= 0")
        require(self.rollout_subject_by in ROLLOUT_SUBJECT_BY, "rollout_subject_by",
                f"one of {', '.join(ROLLOUT_SUBJECT_BY)}, got '{self.rollout_subject_by}'")
        require_positive(self, "rollout_batch", "rollout_lr")
        require(self.xi_0 >= 0, "xi_0", "must be >= 0")
        require(self.gain_tau >= 0, "gain_tau", "must be >= 0 (s; 0: the gain itself)")
        require_positive(self, "xi_lambda")
        require(0 < self.train_fraction < 1, "train_fraction", "must be in (0, 1)")
        require(self.subject_dim >= 0, "subject_dim", "must be >= 0")
        require(self.identity_steps >= 0, "identity_steps", "must be >= 0 (0: off)")
        require(self.identity_steps == 0 or self.subject_dim > 0, "identity_steps",
                "calibrates subject identity: needs human.subject_dim > 0")  # fmt: skip
        require(self.identity_target in IDENTITY_TARGETS, "identity_target",
                f"one of {', '.join(IDENTITY_TARGETS)}, got '{self.identity_target}'")
        # (they key the fit when changed: without the search, another key for one model)
        self._only_with(self.identity_steps > 0, "sets the identity search: only with "
                        "human.identity_steps > 0", "identity_candidates", "identity_episodes",
                        "identity_adaptive", "identity_target", "identity_latent",
                        "identity_parking", "identity_spread_weight", "identity_common_noise",
                        "identity_rounds")
        self._only_with(self.identity_rounds > 0, "sets the rounds after the search: only with "
                        "human.identity_rounds > 0", "identity_round_epochs",
                        "identity_round_steps", "identity_round_episodes",
                        "identity_round_roughness_weight",
                        "identity_round_spread_weight")  # fmt: skip
        require(self.identity_candidates >= 4, "identity_candidates",
                "must be >= 4 (the best quarter, at least two, leads the search)")  # fmt: skip
        for name in ("identity_spread_weight", "identity_round_spread_weight"):
            require(getattr(self, name) >= 0, name, "must be >= 0")
        require(self.identity_round_roughness_weight is None
                or self.identity_round_roughness_weight >= 0, "identity_round_roughness_weight",
                "must be >= 0 (unset: human.rollout_roughness_weight)")  # fmt: skip
        require(self.identity_rounds >= 0, "identity_rounds", "must be >= 0 (0: off)")
        require(self.restarts >= 0, "restarts", "must be >= 0 (0: the fit alone)")
        require(self.restarts == 0 or self.identity_spread_weight > 0, "restarts",
                "keeps the fit whose search left the subjects' spread nearest the panel's: "
                "needs human.identity_steps > 0 and human.identity_spread_weight > 0")  # fmt: skip
        self._only_with(self.restarts > 0, "sets the restarts: only with human.restarts > 0",
                        "restart_stride", "restart_choice")  # fmt: skip
        require(self.restart_choice in RESTART_CHOICES, "restart_choice",
                f"must be one of {', '.join(RESTART_CHOICES)}")  # fmt: skip
        require(self.restart_stride >= 1, "restart_stride", "must be >= 1")
        require_positive(self, "identity_round_epochs", "identity_round_steps")
        for name in ("identity_episodes", "identity_round_episodes"):
            require(getattr(self, name) >= 2, name,
                    "must be >= 2 (a mean's variance needs two episodes)")  # fmt: skip
        require(self.subject_init > 0, "subject_init", "must be > 0")
        require(self.subject_scale >= 0, "subject_scale", "must be >= 0 (0: the average person)")
        require(self.subject in ("random", "panel") or str(self.subject).isdigit(), "subject",
                f"random, panel or a subject's index, got '{self.subject}'")  # fmt: skip
        require_positive(self, "people")

    def _only_with(self, on: bool, message: str, *names: str) -> None:
        """Each of ``names`` left at its default unless ``on`` (the step it sets runs)."""
        for name in names:
            default = type(self).__dataclass_fields__[name].default
            require(on or getattr(self, name) == default, name, message)

    def build(self, cfg: DictConfig, dt: float) -> CVAEHuman:
        """The learned person; ``human.checkpoint`` must be a path (resolved at the top)."""
        model, _ = load_cvae(resolved(self.checkpoint, "human.checkpoint"), cfg)
        return CVAEHuman(model, float(cfg.task.D), self.xi_0, self.xi_lambda, self.force_limit,
                         whom(model, cfg.human), incremental=bool(cfg.env.compile),
                         gain_rate=gain_rate(self.gain_tau, dt))  # fmt: skip
