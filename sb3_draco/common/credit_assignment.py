"""
Credit assignment model of DRACO2 (paper, "Credit Assignment Model", Alg. 4): a GRU encoder over the last
``nu`` featurised steps and an attention decoder whose target sequence is ``(u_1 ... u_nu, r_e)``. The
attention weights of the last output (the one predicting the extrinsic signal ``r_e``) are the credit
``epsilon`` of each step; rows sum to 1.

Two ways to use it: :class:`AttentionCreditAssigner` (a torch module for the DRACO2 algorithm) and
:class:`~sb3_draco.common.credit_reward.CreditAssignmentReward` (a ``VecEnvWrapper`` that keeps per-env windows,
trains on each extrinsic signal and returns credit-weighted payoffs to any stock SB3 algorithm). See
``docs/curiosity-and-credit.md``.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
import torch as th
from torch import nn

from sb3_draco.common.sequence_buffer import (
    RunningMoments,
    check_finite_tensor,
    check_int,
    check_unit_interval,
)

__all__ = ["AttentionCreditAssigner"]

AttentionKind = Literal["additive", "dot"]
ValueSource = Literal["input", "encoder"]
SignalQuery = Literal["learned", "decoder"]


class _Encoded(NamedTuple):
    """The encoder's side of a batch of windows, valid steps first (see ``AttentionCreditAssigner._encode``)."""

    embedded: th.Tensor  # (B, nu, H) per-step embeddings m_k
    encoded: th.Tensor  # (B, nu, H) encoder outputs e_k
    u_orig: th.Tensor  # (B, nu) normalised payoffs, caller's positions, 0 on padding
    u: th.Tensor  # (B, nu) the same, valid steps first
    inv: th.Tensor  # (B, nu) caller's position -> position in this frame
    left_valid: th.Tensor  # (B, nu) bool, valid in this frame
    n_valid: th.Tensor  # (B,)


class AttentionCreditAssigner(nn.Module):
    """
    GRU encoder + content-based attention decoder over a window of ``nu`` steps.

    **Encoder.** Step ``k`` enters as ``x_k = [features_k, u_k / s_u (use_payoffs), actions_k (action_dim)]``,
    is embedded (``Linear + ReLU``: ``m_k``) and run through a GRU: outputs ``e_k``.

    **Decoder.** It emits ``nu + 1`` outputs ``o_0 ... o_nu`` for the targets ``y = (u_1/s_u ... u_nu/s_u,
    r_e/s_e)``. Output ``j`` takes the previous target as input (teacher forcing; a learned start token for
    the first step), so the inputs are payoffs only and **training and inference build them the same way**
    (the last output, which predicts ``r_e``, takes ``u_nu`` plus a learned "signal" token). A GRU runs over
    these inputs from a learned initial state: ``d_j``. Attention is content-based: ``score_jk = v^T tanh(W_q
    q_j + W_k e_k)`` (``attention="additive"``, Bahdanau) or ``(W_q q_j) . (W_k e_k) / sqrt(H)`` (``"dot"``),
    masked to the valid steps, softmax over ``k``: ``alpha_jk``. Context ``c_j = sum_k alpha_jk value_k``,
    output ``o_j = MLP([d_j, c_j])`` (linear, so negative targets are reachable). The query of a payoff
    output is its decoder state, ``q_j = d_j``.

    **The r_e query** (``signal_query``). ``"learned"`` (default): a learned vector, so ``epsilon`` depends on
    the keys only. As the encoder is causal, the weights of a partial window (the first ``n`` steps) are then
    exactly the full-window weights restricted to those steps and renormalised: the credit of a step never
    depends on steps after it, which is what a causal reward rule needs. ``"decoder"``: ``q_nu = d_nu``, the
    textbook choice (the query then depends on the window length and on the payoff sequence).

    **Faithful credit.** By default (``values="input"``) the values are the per-step embeddings ``m_k`` and the
    decoder state never sees the encoder: information about step ``k`` can reach the ``r_e`` prediction only
    through ``alpha_{nu,k}``, so the weights are an attribution, while the keys ``e_k`` still let the relevance
    of a step depend on what preceded it. ``values="encoder"`` uses ``e_k`` (the textbook seq2seq choice; the
    recurrent state can then carry a step's content to later positions and blur the credit).

    **Padding.** ``mask`` marks one contiguous run of valid steps (padding on either side); internally the
    valid steps are moved to the front, so padding side and padding values never matter.

    **Uniform at initialisation.** ``v`` (additive) or ``W_q`` (dot) starts at zero, so a fresh assigner gives
    ``epsilon = 1 / n_valid`` exactly.

    **Targets.** ``s_u`` and ``s_e`` are running means of ``|u|`` and ``|r_e|`` (updated at each signal;
    1 before any data): one normalisation, scale-free, robust to sign. The loss per window is
    ``(1 - w) * mean_valid_j (o_j - u_j/s_u)^2 + w * (o_nu - r_e/s_e)^2`` with ``w = extrinsic_loss_weight``
    (0.5: the single ``r_e`` term weighs as much as the whole payoff part, which otherwise drowns it).

    :param input_dim: width ``D`` of the per-step features
    :param nu: window length
    :param hidden_dim: width ``H`` of embeddings, GRU states and attention
    :param use_payoffs: feed the normalised payoff of each step to the encoder too
    :param action_dim: width of per-step action vectors fed to the encoder (0: none)
    :param attention: ``"additive"`` or ``"dot"``
    :param values: ``"input"`` or ``"encoder"`` (see above)
    :param extrinsic_loss_weight: ``w`` in [0, 1]
    :param signal_query: ``"learned"`` or ``"decoder"`` (see above)
    """

    payoff_moments: RunningMoments
    extrinsic_moments: RunningMoments

    def __init__(
        self,
        input_dim: int,
        nu: int = 32,
        hidden_dim: int = 64,
        use_payoffs: bool = True,
        action_dim: int = 0,
        attention: AttentionKind = "additive",
        values: ValueSource = "input",
        extrinsic_loss_weight: float = 0.5,
        signal_query: SignalQuery = "learned",
    ) -> None:
        super().__init__()
        self.input_dim = check_int("input_dim", input_dim, 1)
        self.nu = check_int("nu", nu, 1)
        self.hidden_dim = check_int("hidden_dim", hidden_dim, 1)
        self.action_dim = check_int("action_dim", action_dim, 0)
        if attention not in ("additive", "dot"):
            raise ValueError(f"attention must be 'additive' or 'dot', got {attention!r}")
        if values not in ("input", "encoder"):
            raise ValueError(f"values must be 'input' or 'encoder', got {values!r}")
        if signal_query not in ("learned", "decoder"):
            raise ValueError(f"signal_query must be 'learned' or 'decoder', got {signal_query!r}")
        self.attention = attention
        self.values = values
        self.signal_query = signal_query
        self.use_payoffs = bool(use_payoffs)
        self.extrinsic_loss_weight = check_unit_interval("extrinsic_loss_weight", extrinsic_loss_weight)
        h = self.hidden_dim
        enc_in = self.input_dim + int(self.use_payoffs) + self.action_dim
        self.embed = nn.Sequential(nn.Linear(enc_in, h), nn.ReLU())
        self.encoder = nn.GRU(h, h, batch_first=True)
        self.target_embed = nn.Sequential(nn.Linear(1, h), nn.ReLU())
        self.start_token = nn.Parameter(0.1 * th.randn(h))
        self.signal_token = nn.Parameter(0.1 * th.randn(h))
        self.signal_query_vector = nn.Parameter(th.randn(h))
        self.decoder_h0 = nn.Parameter(th.zeros(h))
        self.decoder = nn.GRU(h, h, batch_first=True)
        self.query = nn.Linear(h, h, bias=False)
        self.key = nn.Linear(h, h, bias=attention == "additive")
        if attention == "additive":
            self.score = nn.Linear(h, 1, bias=False)
            nn.init.zeros_(self.score.weight)
        else:
            nn.init.zeros_(self.query.weight)
        self.head = nn.Sequential(nn.Linear(2 * h, h), nn.ReLU(), nn.Linear(h, 1))
        self.payoff_moments = RunningMoments()
        self.extrinsic_moments = RunningMoments()
        self.last_entropy = math.nan

    @property
    def device(self) -> th.device:
        """The device of the parameters."""
        return next(self.parameters()).device

    # --- input checks -------------------------------------------------------------------------------------
    def _prepare(
        self,
        features: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor | None,
        mask: np.ndarray | th.Tensor | None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor]:
        feats = th.as_tensor(features, dtype=th.float32, device=self.device)
        if feats.dim() != 3 or feats.shape[1] != self.nu or feats.shape[2] != self.input_dim:
            raise ValueError(
                f"features must have shape (batch, nu={self.nu}, input_dim={self.input_dim}), "
                f"got {tuple(feats.shape)}"
            )
        pay = th.as_tensor(payoffs, dtype=th.float32, device=self.device)
        if tuple(pay.shape) != tuple(feats.shape[:2]):
            raise ValueError(f"payoffs must have shape {tuple(feats.shape[:2])}, got {tuple(pay.shape)}")
        check_finite_tensor("features", feats, "AttentionCreditAssigner")
        check_finite_tensor("payoffs", pay, "AttentionCreditAssigner")
        act = None
        if self.action_dim > 0:
            if actions is None:
                raise ValueError(f"actions of width action_dim={self.action_dim} are required")
            act = th.as_tensor(actions, dtype=th.float32, device=self.device)
            if tuple(act.shape) != (*feats.shape[:2], self.action_dim):
                raise ValueError(
                    f"actions must have shape {(*feats.shape[:2], self.action_dim)}, got {tuple(act.shape)}"
                )
            check_finite_tensor("actions", act, "AttentionCreditAssigner")
        elif actions is not None:
            raise ValueError("actions given but the assigner was built with action_dim=0")
        if mask is None:
            valid = th.ones(feats.shape[:2], dtype=th.bool, device=self.device)
        else:
            valid = th.as_tensor(mask, dtype=th.bool, device=self.device)
            if tuple(valid.shape) != tuple(feats.shape[:2]):
                raise ValueError(f"mask must have shape {tuple(feats.shape[:2])}, got {tuple(valid.shape)}")
            if not bool(valid.any(dim=1).all()):
                raise ValueError("every window needs at least one valid step (mask row all False)")
        return feats, pay, act, valid

    # --- model --------------------------------------------------------------------------------------------
    def _encode(self, feats: th.Tensor, pay: th.Tensor, act: th.Tensor | None, valid: th.Tensor) -> _Encoded:
        """The encoder's side of a window, in a frame where the valid steps come first. Both GRUs are causal,
        so a window of n steps then gives exactly the keys and values of the first n steps of a longer window;
        with the learned r_e query, a partial window's credit is the full-window credit restricted to its
        steps, renormalised."""
        length = pay.shape[1]
        n_valid = valid.sum(dim=1)
        first_valid = valid.to(th.int64).argmax(dim=1)
        positions = th.arange(length, device=pay.device).unsqueeze(0)
        contiguous = (positions >= first_valid[:, None]) & (positions < (first_valid + n_valid)[:, None])
        if not bool((contiguous == valid).all()):
            raise ValueError("mask must mark one contiguous run of valid steps per window")
        perm = (first_valid[:, None] + positions) % length
        u_orig = th.where(valid, pay / self.payoff_moments.abs_scale(), th.zeros_like(pay))
        u = th.gather(u_orig, 1, perm)
        parts = [th.gather(feats, 1, perm[..., None].expand_as(feats))]
        if self.use_payoffs:
            parts.append(u.unsqueeze(-1))
        if act is not None:
            parts.append(th.gather(act, 1, perm[..., None].expand_as(act)))
        embedded = self.embed(th.cat(parts, dim=-1))
        encoded, _ = self.encoder(embedded)
        return _Encoded(
            embedded=embedded,
            encoded=encoded,
            u_orig=u_orig,
            u=u,
            inv=(positions - first_valid[:, None]) % length,
            left_valid=positions < n_valid[:, None],
            n_valid=n_valid,
        )

    def _scores(self, queries: th.Tensor, keys: th.Tensor) -> th.Tensor:
        """Attention scores ``(B, Q, nu)`` of queries ``(B, Q, H)`` over keys ``(B, nu, H)``."""
        if self.attention == "additive":
            return self.score(th.tanh(queries.unsqueeze(2) + keys.unsqueeze(1))).squeeze(-1)
        return queries @ keys.transpose(1, 2) / math.sqrt(self.hidden_dim)

    def _signal_attention(
        self, feats: th.Tensor, pay: th.Tensor, act: th.Tensor | None, valid: th.Tensor
    ) -> th.Tensor:
        """The attention of the ``r_e`` output alone, ``(B, nu)`` in the caller's positions: the last row of
        :meth:`_run`'s attention. With the learned ``r_e`` query it depends on the keys only, so the decoder and
        the payoff outputs are not run."""
        if self.signal_query != "learned":
            return self._run(feats, pay, act, valid)[1][:, -1, :]
        enc = self._encode(feats, pay, act, valid)
        query = self.query(self.signal_query_vector).expand(pay.shape[0], 1, -1)
        scores = self._scores(query, self.key(enc.encoded)).squeeze(1)
        attention = th.softmax(scores.masked_fill(~enc.left_valid, float("-inf")), dim=-1)
        return th.gather(attention, 1, enc.inv)

    def _run(
        self, feats: th.Tensor, pay: th.Tensor, act: th.Tensor | None, valid: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        :return: outputs ``(B, nu + 1)`` (output ``p < nu`` predicts the payoff at position ``p``, the last one
            ``r_e``; 0 on padding), attention ``(B, nu + 1, nu)`` (same rows; padding rows 0), normalised payoffs
            ``(B, nu)``, all in the caller's positions.
        """
        batch, length = pay.shape
        enc = self._encode(feats, pay, act, valid)
        u, inv, n_valid = enc.u, enc.inv, enc.n_valid
        # Decoder input j is target j - 1 (teacher forcing), the learned start token for j = 0. The output at
        # j = n predicts r_e, a different quantity: its input also gets a learned signal token, so that its
        # query can differ from those of the payoff outputs.
        previous = self.target_embed(th.cat([th.zeros(batch, 1, device=u.device), u], dim=1).unsqueeze(-1))
        out_positions = th.arange(length + 1, device=u.device).unsqueeze(0)
        dec_in = th.where((out_positions == 0).unsqueeze(-1), self.start_token, previous)
        is_signal = (out_positions == n_valid[:, None]).unsqueeze(-1).to(dec_in.dtype)
        dec_in = dec_in + is_signal * self.signal_token
        h0 = self.decoder_h0.expand(1, batch, -1).contiguous()
        decoded, _ = self.decoder(dec_in, h0)
        queries = self.query(decoded)
        if self.signal_query == "learned":
            queries = th.where(is_signal.bool(), self.query(self.signal_query_vector), queries)
        scores = self._scores(queries, self.key(enc.encoded))
        scores = scores.masked_fill(~enc.left_valid.unsqueeze(1), float("-inf"))
        attention = th.softmax(scores, dim=-1)
        values = enc.embedded if self.values == "input" else enc.encoded
        context = attention @ values
        out_left = self.head(th.cat([decoded, context], dim=-1)).squeeze(-1)
        # Back to the caller's positions: payoff outputs/rows at inv, the r_e output/row at index n.
        last = n_valid[:, None]
        signal_out = th.gather(out_left, 1, last)
        signal_att = th.gather(attention, 1, last[..., None].expand(batch, 1, length))
        payoff_out = th.gather(out_left[:, :length], 1, inv) * valid
        payoff_att = th.gather(attention[:, :length], 1, inv[..., None].expand(batch, length, length))
        payoff_att = payoff_att * valid.unsqueeze(-1)
        att_all = th.cat([payoff_att, signal_att], dim=1)
        att_all = th.gather(att_all, 2, inv.unsqueeze(1).expand(batch, length + 1, length))
        return th.cat([payoff_out, signal_out], dim=1), att_all, enc.u_orig

    def forward(
        self,
        features: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor | None = None,
        mask: np.ndarray | th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        :param features: ``(B, nu, input_dim)``
        :param payoffs: ``(B, nu)`` raw immediate payoffs
        :param actions: ``(B, nu, action_dim)`` when ``action_dim > 0``
        :param mask: ``(B, nu)`` bool, True for real steps (default: all)
        :return: decoder outputs ``(B, nu + 1)`` (normalised units) and attention ``(B, nu + 1, nu)``
        """
        outputs, attention, _ = self._run(*self._prepare(features, payoffs, actions, mask))
        return outputs, attention

    def weights(
        self,
        features: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor | None = None,
        mask: np.ndarray | th.Tensor | None = None,
    ) -> th.Tensor:
        """
        Credit weights ``epsilon``: the attention of the last output (the ``r_e`` prediction) over the steps.

        :return: ``(B, nu)``, rows sum to 1, zero on masked steps
        """
        return self._signal_attention(*self._prepare(features, payoffs, actions, mask))

    def credit_multipliers(
        self,
        features: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor | None = None,
        mask: np.ndarray | th.Tensor | None = None,
    ) -> th.Tensor:
        """
        ``n_valid * epsilon``: per-step multipliers of the payoffs whose mean over the valid steps is 1 (uniform
        attention leaves payoffs unchanged). Pass these as ``epsilon`` to ``CuriosityModule.intrinsic_reward``.

        :return: ``(B, nu)``
        """
        feats, pay, act, valid = self._prepare(features, payoffs, actions, mask)
        attention = self._signal_attention(feats, pay, act, valid)
        return attention * valid.sum(dim=1, keepdim=True).to(attention.dtype)

    @staticmethod
    def attention_entropy(epsilon: th.Tensor) -> th.Tensor:
        """
        :param epsilon: ``(B, nu)`` weights (rows sum to 1)
        :return: ``(B,)`` entropy in nats (``log(n_valid)`` for uniform weights, 0 for a one-hot)
        """
        safe = epsilon.clamp_min(1e-12)
        return -(epsilon * safe.log()).sum(dim=-1)

    def _loss_from(
        self, feats: th.Tensor, pay: th.Tensor, act: th.Tensor | None, valid: th.Tensor, extrinsic: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        outputs, attention, u = self._run(feats, pay, act, valid)
        valid_f = valid.to(outputs.dtype)
        payoff_error = ((outputs[:, :-1] - u).pow(2) * valid_f).sum(dim=1) / valid_f.sum(dim=1)
        target = extrinsic / self.extrinsic_moments.abs_scale()
        extrinsic_error = (outputs[:, -1] - target).pow(2)
        w = self.extrinsic_loss_weight
        loss = ((1.0 - w) * payoff_error + w * extrinsic_error).mean()
        return loss, attention[:, -1, :]

    def _extrinsic(self, extrinsic: np.ndarray | th.Tensor, batch: int) -> th.Tensor:
        ext = th.as_tensor(extrinsic, dtype=th.float32, device=self.device).reshape(-1)
        if ext.shape[0] != batch:
            raise ValueError(f"extrinsic must have shape ({batch},), got {tuple(ext.shape)}")
        if bool(th.isinf(ext).any()):
            raise ValueError("AttentionCreditAssigner: extrinsic rewards contain inf")
        return ext

    def loss(
        self,
        features: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        extrinsic: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor | None = None,
        mask: np.ndarray | th.Tensor | None = None,
    ) -> th.Tensor:
        """
        MSE over the target sequence ``(u_1 ... u_nu, r_e)`` (weights in the class docstring).

        :param features: ``(B, nu, input_dim)``
        :param payoffs: ``(B, nu)``
        :param extrinsic: ``(B,)`` the signal ``r_e`` ending each window (must be finite)
        :param actions: ``(B, nu, action_dim)`` when ``action_dim > 0``
        :param mask: ``(B, nu)`` valid steps
        :return: scalar loss
        """
        feats, pay, act, valid = self._prepare(features, payoffs, actions, mask)
        ext = self._extrinsic(extrinsic, feats.shape[0])
        check_finite_tensor("extrinsic rewards", ext, "AttentionCreditAssigner")
        return self._loss_from(feats, pay, act, valid, ext)[0]

    @th.no_grad()
    def update_statistics(
        self,
        payoffs: np.ndarray | th.Tensor,
        extrinsic: np.ndarray | th.Tensor,
        mask: np.ndarray | th.Tensor | None = None,
    ) -> None:
        """
        Add the valid payoffs and the signals of new windows to the running scales ``s_u``, ``s_e``.

        :param payoffs: ``(B, nu)``
        :param extrinsic: ``(B,)`` finite signals
        :param mask: ``(B, nu)`` valid steps (default: all)
        """
        pay = th.as_tensor(payoffs).detach().to("cpu", th.float64)
        ext = th.as_tensor(extrinsic).detach().to("cpu", th.float64).reshape(-1)
        check_finite_tensor("payoffs", pay, "AttentionCreditAssigner")
        check_finite_tensor("extrinsic rewards", ext, "AttentionCreditAssigner")
        valid = th.ones_like(pay, dtype=th.bool) if mask is None else th.as_tensor(mask).to("cpu", th.bool)
        self.payoff_moments.update(pay[valid])
        self.extrinsic_moments.update(ext)

    def train_on_signal(
        self,
        features: np.ndarray | th.Tensor,
        payoffs: np.ndarray | th.Tensor,
        extrinsic: np.ndarray | th.Tensor,
        optimizer: th.optim.Optimizer,
        n_updates: int = 1,
        actions: np.ndarray | th.Tensor | None = None,
        mask: np.ndarray | th.Tensor | None = None,
        update_stats: bool = True,
        max_grad_norm: float | None = 1.0,
    ) -> float:
        """
        Train on windows that end with an extrinsic signal. Rows whose signal is NaN (no signal) are dropped;
        if none is left nothing changes (parameters and statistics) and NaN is returned.

        :param features: ``(B, nu, input_dim)``
        :param payoffs: ``(B, nu)``
        :param extrinsic: ``(B,)`` signals (NaN = none)
        :param optimizer: optimiser over this module's parameters
        :param n_updates: gradient steps
        :param actions: ``(B, nu, action_dim)`` when ``action_dim > 0``
        :param mask: ``(B, nu)`` valid steps
        :param update_stats: add these windows to the running target scales first
        :param max_grad_norm: gradient clipping (None: off)
        :return: the loss of the last gradient step (NaN if no row carried a signal)
        """
        check_int("n_updates", n_updates, 1)
        feats, pay, act, valid = self._prepare(features, payoffs, actions, mask)
        ext = self._extrinsic(extrinsic, feats.shape[0])
        keep = ~th.isnan(ext)
        if not bool(keep.any()):
            return math.nan
        feats, pay, valid, ext = feats[keep], pay[keep], valid[keep], ext[keep]
        act = act[keep] if act is not None else None
        if update_stats:
            self.update_statistics(pay.cpu(), ext.cpu(), valid.cpu())
        self.train()
        loss_value = math.nan
        for _ in range(n_updates):
            loss, epsilon = self._loss_from(feats, pay, act, valid, ext)
            if not bool(th.isfinite(loss)):
                raise RuntimeError(
                    "credit assignment loss is NaN/inf (check the learning rate and input scales)"
                )
            optimizer.zero_grad()
            loss.backward()
            if max_grad_norm is not None:
                nn.utils.clip_grad_norm_(self.parameters(), max_grad_norm)
            optimizer.step()
            loss_value = float(loss.detach())
            self.last_entropy = float(self.attention_entropy(epsilon.detach()).mean())
        return loss_value
