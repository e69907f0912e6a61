"""The architecture's epoch written plainly in NumPy with ``Robot.step``: the oracle for ``run_epoch``.

SPEC §5 and the variants of the ``imitation.architecture`` docstring, transcribed without
the kernels' storage tricks: every network is run through its unpacked weight blocks,
λ is formed in the log domain from the variant's priors, and the weight changes of all
networks of a step are computed before any is applied. Used by ``test_networks`` (the
thesis scheme, truncated BPTT, both couplings) and ``test_variants`` (every variant,
online and batch learning, the predictors' two inputs, responsibilities per joint group).
"""

from __future__ import annotations

import math

import numpy as np
from _helpers import sigmoid, unpack_elman, weight_offsets

from imitation.architecture import FWD, INV, NETWORK_KINDS, RP, VARIANT_SCHEMES, ArchitectureSpec
from imitation.networks import n_params
from imitation.targets import Targets
from sim.robot import Robot


class _Networks:
    """Every network of the architecture on the weights ``w``, with its inputs and hidden states."""

    def __init__(self, spec: ArchitectureSpec, w: np.ndarray):
        self.spec, self.w = spec, w
        self.shapes = {FWD: spec.forward, INV: spec.inverse, RP: spec.rp}
        self.offs = weight_offsets(spec)
        self.clear()

    def clear(self) -> None:
        """Memories cleared: per network, inputs [] and hidden states [h_0 = 0]."""
        self.hist = {key: ([], [np.zeros(self.shapes[key[1]].n_hidden)]) for key in self.offs}

    def _blocks(self, key):
        shape = self.shapes[key[1]]
        return unpack_elman(self.w[self.offs[key]:self.offs[key] + n_params(shape)], shape)

    def _memory(self, key) -> bool:
        return NETWORK_KINDS[key[1]] in self.spec.memory

    def run(self, key, x: np.ndarray) -> np.ndarray:
        """Network ``key`` = (module, kind) on input ``x``; its context is its last hidden state
        (none for a kind without memory: a feedforward network)."""
        w_in, w_ctx, b_h, w_out, b_o = self._blocks(key)
        xs, hs = self.hist[key]
        h = sigmoid(w_in @ x + (w_ctx @ hs[-1] if self._memory(key) else 0.0) + b_h)
        xs.append(x.copy())
        hs.append(h)
        return sigmoid(w_out @ h + b_o)

    def change(self, key, t: int, y: np.ndarray, err: np.ndarray, scale: float) -> np.ndarray:
        """(5.6) with truncated BPTT: the weight change of network ``key`` for output ``y`` of step t."""
        w_in, w_ctx, b_h, w_out, _b_o = self._blocks(key)
        xs, hs = self.hist[key]
        d_o = scale * err * y * (1 - y)
        g_out, g_bo = np.outer(d_o, hs[t + 1]), d_o
        d_h = (w_out.T @ d_o) * hs[t + 1] * (1 - hs[t + 1])
        g_in, g_ctx, g_bh = np.zeros_like(w_in), np.zeros_like(w_ctx), np.zeros_like(b_h)
        s = t
        for k in range(self.spec.bptt_depth):
            g_in += np.outer(d_h, xs[s])
            g_bh += d_h
            if not self._memory(key):  # feedforward: no context, nothing flows back in time
                break
            g_ctx += np.outer(d_h, hs[s])
            if k + 1 == self.spec.bptt_depth or s == 0:
                break
            d_h = (w_ctx.T @ d_h) * hs[s] * (1 - hs[s])
            s -= 1
        return np.concatenate([g_in.ravel(), g_ctx.ravel(), g_bh, g_out.ravel(), g_bo])


def _proportioned(lam: np.ndarray, P: float) -> np.ndarray:
    """Thesis §6.4.4: the winner's λ × P, renormalised."""
    boosted = lam.copy()
    boosted[np.argmax(lam)] *= P
    return boosted / boosted.sum()


def reference_epochs(spec: ArchitectureSpec, targets: Targets, w: np.ndarray, epochs: int = 1) -> list[dict]:
    """``epochs`` learning epochs from ``targets.initial``; ``w`` (weights and state) changes in place.

    Returns one dict per epoch of (T, ...) arrays: ``lam``, ``p``, ``u`` and ``theta``
    (the angles after each step).
    """
    s = VARIANT_SCHEMES[spec.variant]
    nets = _Networks(spec, w)
    off = spec.n_net_params  # the networks' weights; then the state
    n, T, K, M, P = spec.n_modules, targets.steps, spec.feedback_gain, spec.output_gain, spec.error_proportion
    rates = {FWD: spec.rate_forward, INV: spec.rate_inverse, RP: spec.rate_rp}
    robot = Robot(targets.joints)
    xt_all = robot.scale(targets.angles)
    ctx = targets.context_signal()
    usage = w[off + 1:off + 1 + n] if spec.n_state else None
    C = ctx.shape[1]
    owned_mean = w[off + 1 + n:off + 1 + n + C * n].reshape(C, n) if spec.ownership > 0 else None  # views into w
    owned_steps = w[off + 1 + n + C * n:off + 1 + n + C * n + C] if spec.ownership > 0 else None
    groups = np.asarray(spec.joint_groups or (0,) * spec.n_joints)
    own_target = spec.inverse_target == "own"  # each module towards the whole command (mixture + feedback error)
    logs = []
    for epoch in range(epochs):
        sigma = spec.sigma
        if s.anneal:
            sigma = spec.sigma + (spec.sigma_start - spec.sigma) * math.exp(-epoch / spec.sigma_epochs)
        nets.clear()
        batch = np.zeros_like(w)
        theta = robot.reset(targets.initial)
        x = robot.scale(theta)
        u_fb = np.zeros(spec.n_joints)
        sq_prev, lam_prev, lam_joint_prev = None, None, None
        out = {"lam": [], "p": [], "u": [], "theta": []}
        for t in range(T):
            rp_x = ctx[t] if spec.rp_input == "context" else np.concatenate([ctx[t], x])
            p = np.array([nets.run((i, RP), rp_x)[0] for i in range(n)])
            y_inv = [nets.run((i, INV), np.concatenate([x, xt_all[t]])) for i in range(n)]
            u_mod = [M * (2 * y - 1) for y in y_inv]
            # (5.2)+(5.3) in the log domain, from the variant's priors
            a = np.log(np.maximum(p, 1e-300))
            if s.conscience:
                a = a - spec.balance * np.log(np.maximum(n * usage, 1e-300))
            c = int(np.argmax(ctx[t])) if ctx[t].max() > 0.5 else -1
            if owned_mean is not None and c >= 0:  # ownership: −γ max over other seen contexts of F[c', i]
                others = [k for k in range(C) if k != c and owned_steps[k] > 0]
                gamma = spec.ownership * (1.0 - math.exp(-epoch / spec.ownership_onset) if spec.ownership_onset > 0 else 1.0)
                o = owned_mean[others].max(axis=0) if others else np.zeros(n)
                if spec.ownership_exclusive and owned_steps[c] > 0:  # and what each owns of c less than its main module
                    o = np.maximum(o, owned_mean[c].max() - owned_mean[c])
                a = a - gamma * o
            evidence = np.zeros(n) if sq_prev is None else -sq_prev.sum(axis=1) / (2 * sigma**2)  # t = 0: the priors
            lik = np.exp(evidence - evidence.max())
            lik /= lik.sum()
            if spec.n_groups == 1:
                if s.temporal and t > 0:
                    a = a + np.log((1 - spec.switch_prior) * lam_prev + spec.switch_prior / n)
                lam = np.exp(a + evidence - np.max(a + evidence))
                lam /= lam.sum()
                lam_joint = np.tile(lam, (spec.n_joints, 1))
            else:  # each group: its joints' evidence and its own temporal prior
                lam_joint = np.empty((spec.n_joints, n))
                for grp in range(spec.n_groups):
                    mine = groups == grp
                    ag = a.copy()
                    if s.temporal and t > 0:
                        ag = ag + np.log((1 - spec.switch_prior) * lam_joint_prev[mine][0] + spec.switch_prior / n)
                    ev = np.zeros(n) if sq_prev is None else -sq_prev[:, mine].sum(axis=1) / (2 * sigma**2)
                    lg = np.exp(ag + ev - np.max(ag + ev))
                    lam_joint[mine] = lg / lg.sum()
                lam = lam_joint.mean(axis=0)  # the joints' mean
            u = u_fb + sum(lam_joint[:, i] * u_mod[i] for i in range(n))  # (5.5), each joint by its group's λ
            xhat = [nets.run((i, FWD), np.concatenate([x, y_inv[i] if spec.coupling == "paired" else (u / M + 1) / 2]))
                    for i in range(n)]
            theta = robot.step(u)
            x_next = robot.scale(theta)
            u_fb_t = u_fb  # the feedback part of u: u − u_fb,t is the modules' mixed command
            u_fb = K * (targets.angles[t] - theta)  # (5.4)
            lam_l = _proportioned(lam, P)
            learn_joint = np.array([_proportioned(row, P) for row in lam_joint])  # (J, n): each output's gate
            if s.conscience:
                usage += spec.usage_rate * (lam - usage)
            if owned_mean is not None and c >= 0:
                owned_steps[c] += 1
                owned_mean[c] += (lam - owned_mean[c]) / owned_steps[c]
            rp_target = {0: lam_l, 1: lam, 2: lik}[s.rp_target]
            step = np.zeros_like(w)
            for i in range(n):  # (5.6); per joint group: each output's error gated by its group's λ̃
                gate = learn_joint[:, i] if spec.n_groups > 1 else lam_l[i]
                for kind, y, err, scale in (
                    (FWD, xhat[i], (x_next - xhat[i]) * gate, rates[FWD]),
                    (INV, y_inv[i], (u_fb + (u - u_fb_t - u_mod[i] if own_target else 0.0)) / (2 * M) * gate, rates[INV]),
                    (RP, np.array([p[i]]), np.array([rp_target[i] - p[i]]), rates[RP]),
                ):
                    dw = nets.change((i, kind), t, y, err, scale)
                    step[nets.offs[i, kind]:nets.offs[i, kind] + len(dw)] += dw
            if spec.learning == "online":
                w += step
            else:
                batch += step
            sq_prev = np.array([(x_next - xh) ** 2 for xh in xhat])  # (n, J)
            lam_prev, lam_joint_prev = lam, lam_joint
            x = x_next
            out["lam"].append(lam); out["p"].append(p); out["u"].append(u); out["theta"].append(theta.copy())
        w += batch
        if spec.n_state:
            w[off] += 1.0
        logs.append({k: np.array(v) for k, v in out.items()})
    return logs
