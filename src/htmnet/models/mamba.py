"""Selective state-space scan and the Mamba mixer (paper eq. 1, 2 and 5).

The discretised SSM of eq. 2 with the input-dependent step of Mamba is, per channel ``d`` and
state ``n``::

    h_t = exp(delta_t * A) * h_{t-1} + delta_t * B_t * u_t          (zero-order hold on A,
    y_t = <h_t, C_t> + D * u_t                                        Euler step on B)

and the mixer (eq. 5) wraps it as ``out_proj(SSM(SiLU(conv1d(x))) * SiLU(z))`` with
``x, z = in_proj(X)``. Everything here follows ``mamba_ssm`` (state-spaces/mamba):
:func:`selective_scan` has the arguments and meaning of ``selective_scan_fn`` and
:class:`Mamba` the parameter names, shapes and initialisation of
``mamba_ssm.modules.mamba_simple.Mamba``, so one state dict serves the pure-PyTorch scan and the
CUDA kernel.

Three scan implementations share one contract:

- ``"cuda"``: ``mamba_ssm``'s fused kernel (needs its CUDA build; optional GPU extra).
- ``"parallel"`` (the pure-PyTorch default): the recurrence ``h_t = a_t h_{t-1} + b_t`` solved by
  an odd-even (pairwise) associative reduction in ``ceil(log2 L)`` levels with no Python loop
  over ``L``, any ``L``. A custom autograd function gives the backward pass as the reverse scan
  ``g_t = dL/dh_t + a_{t+1} g_{t+1}``, ``dL/db_t = g_t``, ``dL/da_t = g_t h_{t-1}``: it keeps only
  the states (no level of the reduction) and recomputes the decays.
- ``"reference"``: a plain loop over ``L``, the same computation as ``selective_scan_ref``.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn
from torch.autograd.function import once_differentiable

from htmnet.core.autocast import autocast_off
from htmnet.core.errors import UserInputError

SCAN_BACKENDS = ("auto", "parallel", "reference", "cuda")
SCAN_BLOCK_BYTES = 8 * 2**20
"""Without autograd the parallel scan runs over blocks of channels whose states (L x batch x
channels x N, fp32) take at most this many bytes. BF-4's bottleneck at 320x240 and batch 8 has
(300, 8, 384, 16) states, 56 MiB: one scan over them took 135 ms of one CPU thread, over blocks of
14 MiB or less 70-73 ms (at batch 2, 14 MiB whole: 17.8 ms against 16.6 ms in 7 MiB blocks)."""


_MAMBA_SSM_SCAN_FN: list = []
"""The looked-up kernel (empty until the first lookup): a plain global that ``torch.compile`` reads
as a constant, where a ``functools.cache`` would be traced through and its import break the graph."""


def mamba_ssm_scan_fn():
    """``mamba_ssm``'s ``selective_scan_fn`` when its CUDA build imports, else ``None`` (looked up once:
    :class:`Mamba` looks it up when it is built, so that a compiled forward pass only reads it)."""
    if not _MAMBA_SSM_SCAN_FN:
        try:
            from mamba_ssm.ops.selective_scan_interface import selective_scan_fn
        except (ImportError, OSError):  # not installed, or its CUDA extension cannot load
            selective_scan_fn = None
        _MAMBA_SSM_SCAN_FN.append(selective_scan_fn)
    return _MAMBA_SSM_SCAN_FN[0]


def _check_scan_inputs(u, delta, A, B, C, D, z, delta_bias) -> None:
    if u.dim() != 3:
        raise UserInputError(f"selective_scan: u must be (batch, channels, L), got shape {tuple(u.shape)}")
    batch, channels, length = u.shape
    if length == 0:
        raise UserInputError("selective_scan: the sequence is empty (L = 0)")
    if delta.shape != u.shape:
        raise UserInputError(f"selective_scan: delta must have u's shape {tuple(u.shape)}, got {tuple(delta.shape)}")
    if A.dim() != 2 or A.shape[0] != channels or A.is_complex():
        raise UserInputError(f"selective_scan: A must be real (channels={channels}, N), got shape {tuple(A.shape)}")
    expected_bc = (batch, A.shape[1], length)
    for name, tensor in (("B", B), ("C", C)):
        if tuple(tensor.shape) != expected_bc:
            raise UserInputError(
                f"selective_scan: {name} must be (batch, N, L) = {expected_bc}, got {tuple(tensor.shape)}"
            )
    if z is not None and z.shape != u.shape:
        raise UserInputError(f"selective_scan: z must have u's shape {tuple(u.shape)}, got {tuple(z.shape)}")
    for name, tensor in (("D", D), ("delta_bias", delta_bias)):
        if tensor is not None and tuple(tensor.shape) != (channels,):
            raise UserInputError(f"selective_scan: {name} must be (channels={channels},), got {tuple(tensor.shape)}")


def _discretisation_step(delta, delta_bias, delta_softplus):
    """delta (+ delta_bias) (-> softplus), in fp32 as mamba_ssm computes it."""
    delta = delta.float()
    if delta_bias is not None:
        delta = delta + delta_bias[..., None].float()
    if delta_softplus:
        delta = F.softplus(delta)
    return delta


def _scan_output(y, u, D, z, dtype):
    """y + D * u, gated by SiLU(z), cast back to the input dtype (mamba_ssm's epilogue)."""
    if D is not None:
        y = y + u * D[:, None].float()
    if z is not None:
        y = y * F.silu(z.float())
    return y.to(dtype)


def _pairwise_scan_(a: torch.Tensor, b: torch.Tensor, reverse: bool) -> torch.Tensor:
    """Solve ``h_t = a_t * h_{t-1} + b_t`` along dim 0 in place of ``b`` and return it.

    ``reverse`` solves ``h_t = a_t * h_{t+1} + b_t`` instead. The state before the element where
    the scan starts is zero, so that element's coefficient never multiplies a state. ``a`` is only
    read.

    Odd-even reduction: neighbouring pairs are combined with the associative operator
    ``(a2, b2) o (a1, b1) = (a2 * a1, a2 * b1 + b2)`` into the second element of each pair (in scan
    order), the half-length problem is solved recursively on those elements (``ceil(log2 L)``
    levels, O(L) work), and one multiply-add from its solved predecessor gives every other element
    (for an odd length, the unpaired last one too). Dim 0 varies slowest, so every slice is a run
    of whole contiguous blocks.
    """
    length = a.shape[0]
    if length == 1:
        return b
    half, odd = divmod(length, 2)
    if reverse:
        landing, feeding = slice(odd, None, 2), slice(odd + 1, None, 2)
        rest, incoming = slice(1 - odd, length - 1, 2), slice(2 - odd, None, 2)
    else:
        landing, feeding = slice(1, None, 2), slice(0, 2 * half, 2)
        rest, incoming = slice(2, None, 2), slice(1, length - 1, 2)
    a_landing, b_landing = a[landing], b[landing]
    b_landing.addcmul_(a_landing, b[feeding])
    _pairwise_scan_(a_landing * a[feeding], b_landing, reverse)
    b[rest].addcmul_(a[rest], b[incoming])
    return b


def _contract_state(x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """sum_n x[l, b, d, n] v[l, b, n] as one batched matrix-vector product."""
    return torch.matmul(x, v.unsqueeze(-1)).squeeze(-1)


def _contract_channels(x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """sum_d x[l, b, d, n] v[l, b, d] as one batched matrix-vector product."""
    return torch.matmul(x.transpose(-1, -2), v.unsqueeze(-1)).squeeze(-1)


class _SelectiveScan(torch.autograd.Function):
    """y_t = <h_t, C_t>, h_t = exp(delta_t A) h_{t-1} + delta_t u_t B_t, time-first layout.

    Inputs delta, u: (L, batch, channels); A: (channels, N); B, C: (L, batch, N), all fp32.
    Returns y (L, batch, channels) and the last state (batch, channels, N), fp32. Only the states
    h are kept for backward; the decays are recomputed. The whole recurrence runs in fp32 with
    autocast off (its products decay over hundreds of steps: bf16's 8-bit mantissa would lose
    them); gradients arriving in a lower precision are promoted. Backward runs the reverse scan
    ``g_t = dL/dh_t + a_{t+1} g_{t+1}`` and reduces ``g`` (= dL/db_t) and ``g_t h_{t-1} a_t``
    (= dL/d(delta_t A)) onto the inputs with batched matrix products.
    """

    @staticmethod
    def forward(ctx, delta, A, u, B, C):
        decay = torch.mul(delta.unsqueeze(-1), A).exp_()
        states = _pairwise_scan_(decay, (delta * u).unsqueeze(-1) * B.unsqueeze(2), reverse=False)
        ctx.save_for_backward(delta, A, u, B, C, states)
        y = _contract_state(states, C)
        return y, states[-1].clone()

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_y, grad_last_state):
        delta, A, u, B, C, states = ctx.saved_tensors
        # arrives as a view of the (batch, channels, L) gradient, in bf16/fp16 under autocast
        grad_y = grad_y.float().contiguous()
        grad_last_state = grad_last_state.float()
        grad_C = _contract_channels(states, grad_y)
        grad_states = grad_y.unsqueeze(-1) * C.unsqueeze(2)
        grad_states[-1] += grad_last_state
        next_decay = torch.empty_like(states)  # next_decay[t] = a_{t+1}
        torch.mul(delta[1:].unsqueeze(-1), A, out=next_decay[:-1]).exp_()
        next_decay[-1] = 0.0
        grad_drive = _pairwise_scan_(next_decay, grad_states, reverse=True)
        grad_delta_u = _contract_state(grad_drive, B)
        grad_B = _contract_channels(grad_drive, delta * u)
        grad_exponent = next_decay[:-1].mul_(grad_drive[1:]).mul_(states[:-1])  # dL/d(delta_t A), t >= 1
        grad_delta = grad_delta_u * u
        grad_delta[1:] += (grad_exponent * A).sum(-1)
        grad_A = grad_exponent.mul_(delta[1:].unsqueeze(-1)).sum((0, 1))
        return grad_delta, grad_A, grad_delta_u * delta, grad_B, grad_C


def selective_scan_parallel(
    u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False, return_last_state=False
):
    """Selective scan by a log-depth parallel scan (pure PyTorch, differentiable, any L).

    Same arguments and result as :func:`selective_scan`. The states are laid out
    (L, batch, channels, N), time slowest, so the reduction slices whole blocks. On the CPU,
    when no input needs a gradient, the channels are scanned in blocks of at most
    :data:`SCAN_BLOCK_BYTES` of states (channels are independent; the result is the same to float
    rounding): blocks that stay in the caches pay there, while on a GPU they would only multiply the
    kernel launches (thousands per pass at 320x240).
    """
    _check_scan_inputs(u, delta, A, B, C, D, z, delta_bias)
    batch, channels, length = u.shape
    inputs = (u, delta, A, B, C, D, z, delta_bias)
    block = channels
    needs_grad = torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in inputs)
    if u.device.type == "cpu" and not needs_grad:
        block = max(1, SCAN_BLOCK_BYTES // (4 * length * batch * A.shape[1]))
    if block >= channels:
        out, last_state = _scan_channels(*inputs, delta_softplus)
    else:
        blocks = -(-channels // block)
        by_channel = [
            [None] * blocks if t is None else t.split(block, dim=1 if t.dim() == 3 else 0)
            for t in (u, delta, A, D, z, delta_bias)
        ]
        pieces = [
            _scan_channels(u_, delta_, A_, B, C, D_, z_, bias_, delta_softplus)
            for u_, delta_, A_, D_, z_, bias_ in zip(*by_channel)
        ]
        out = torch.cat([piece[0] for piece in pieces], dim=1)
        last_state = torch.cat([piece[1] for piece in pieces], dim=1)
    return (out, last_state) if return_last_state else out


def _scan_channels(u, delta, A, B, C, D, z, delta_bias, delta_softplus):
    """:func:`selective_scan_parallel` over all the channels it is given: (out, last state)."""
    dtype_in = u.dtype
    u = u.float()
    delta = _discretisation_step(delta, delta_bias, delta_softplus)

    def time_first(x):
        return x.float().permute(2, 0, 1).contiguous()

    with autocast_off(u.device):
        y, last_state = _SelectiveScan.apply(time_first(delta), A.float(), time_first(u), time_first(B), time_first(C))
    return _scan_output(y.permute(1, 2, 0), u, D, z, dtype_in), last_state


def selective_scan_reference(
    u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False, return_last_state=False
):
    """Selective scan by a sequential loop over L (the semantics of ``selective_scan_ref``).

    Kept as the readable reference that the parallel scan and the CUDA kernel are tested against.
    """
    _check_scan_inputs(u, delta, A, B, C, D, z, delta_bias)
    dtype_in = u.dtype
    u = u.float()
    delta = _discretisation_step(delta, delta_bias, delta_softplus)
    B, C = B.float(), C.float()
    decay = torch.exp(torch.einsum("bdl,dn->bdln", delta, A.float()))
    drive = torch.einsum("bdl,bnl,bdl->bdln", delta, B, u)
    state = u.new_zeros(u.shape[0], u.shape[1], A.shape[1])
    ys = []
    for t in range(u.shape[2]):
        state = decay[:, :, t] * state + drive[:, :, t]
        ys.append(torch.einsum("bdn,bn->bd", state, C[:, :, t]))
    out = _scan_output(torch.stack(ys, dim=2), u, D, z, dtype_in)
    return (out, state) if return_last_state else out


def selective_scan(
    u,
    delta,
    A,
    B,
    C,
    D=None,
    z=None,
    delta_bias=None,
    delta_softplus=False,
    return_last_state=False,
    *,
    backend: str = "auto",
):
    """Mamba's selective scan, ``mamba_ssm.ops.selective_scan_interface.selective_scan_fn``.

    Args:
        u: input, (batch, channels, L).
        delta: step before bias/softplus, (batch, channels, L).
        A: state matrix (diagonal per channel), real, (channels, N).
        B, C: input-dependent input and output projections, (batch, N, L).
        D: skip weight, (channels,), optional.
        z: gate, (batch, channels, L), optional; the output is multiplied by SiLU(z).
        delta_bias: added to delta before the softplus, (channels,), optional.
        delta_softplus: apply softplus to delta (+ bias).
        return_last_state: also return the final state h_L, (batch, channels, N).
        backend: ``"auto"`` (mamba_ssm's CUDA kernel when it imports and ``u`` is on CUDA, else
            ``"parallel"``), ``"parallel"``, ``"reference"`` or ``"cuda"``.

    Returns:
        out (batch, channels, L) in u's dtype, and the last state when asked for. mamba_ssm's
        kernel (``"cuda"``, and ``"auto"`` on a GPU where it imports) returns the last state
        without a gradient (its backward ignores it); the pure-PyTorch scans propagate it.
    """
    if backend not in SCAN_BACKENDS:
        raise UserInputError(f"selective_scan: backend must be one of {SCAN_BACKENDS}, got {backend!r}")
    args = (u, delta, A, B, C, D, z, delta_bias, delta_softplus, return_last_state)
    if backend == "reference":
        return selective_scan_reference(*args)
    if backend in ("auto", "cuda"):
        cuda_scan = mamba_ssm_scan_fn() if u.is_cuda or backend == "cuda" else None
        if cuda_scan is not None and u.is_cuda:
            return cuda_scan(*args)
        if backend == "cuda":
            raise UserInputError(
                "selective_scan(backend='cuda') needs mamba_ssm's CUDA build (pip install mamba-ssm on a "
                f"CUDA machine) and CUDA tensors; mamba_ssm importable: {cuda_scan is not None}, "
                f"u on {u.device}. Use backend='auto' or 'parallel' to fall back to pure PyTorch."
            )
    return selective_scan_parallel(*args)


class Mamba(nn.Module):
    """The Mamba mixer (paper eq. 5), ``mamba_ssm.modules.mamba_simple.Mamba`` without the fast path.

    ``X -> in_proj -> (x, z)``; ``x -> causal depthwise conv1d -> SiLU -> selective SSM``;
    ``y * SiLU(z) -> out_proj``. Parameters, names and initialisation are mamba_ssm's:

    - ``in_proj`` (d_model -> 2 * d_inner), ``out_proj`` (d_inner -> d_model): nn.Linear, default
      init, no bias unless ``bias``; d_inner = expand * d_model.
    - ``conv1d``: depthwise, kernel d_conv, padding d_conv - 1 truncated to L (causal).
    - ``x_proj`` (d_inner -> dt_rank + 2 d_state, no bias) gives dt, B, C;
      ``dt_proj`` (dt_rank -> d_inner): weight U(-s, s) with s = dt_scale / sqrt(dt_rank)
      (or the constant s for ``dt_init="constant"``), bias the inverse softplus of
      dt = exp(U(log dt_min, log dt_max)) clamped to >= dt_init_floor.
    - ``A_log`` = log(1..d_state) per channel (A = -exp(A_log), S4D-real), ``D`` = 1.

    Args:
        d_model: token width C.
        d_state: SSM state size N.
        d_conv: causal conv kernel.
        expand: E, inner width E * C.
        dt_rank: rank of the dt projection; ``"auto"`` = ceil(d_model / 16).
        scan_backend: see :func:`selective_scan`.

    Forward: (batch, L, d_model) -> (batch, L, d_model).
    """

    def __init__(
        self,
        d_model: int,
        d_state: int = 16,
        d_conv: int = 4,
        expand: int = 2,
        dt_rank: int | str = "auto",
        dt_min: float = 0.001,
        dt_max: float = 0.1,
        dt_init: str = "random",
        dt_scale: float = 1.0,
        dt_init_floor: float = 1e-4,
        conv_bias: bool = True,
        bias: bool = False,
        scan_backend: str = "auto",
    ) -> None:
        super().__init__()
        if scan_backend not in SCAN_BACKENDS:
            raise UserInputError(f"Mamba: scan_backend must be one of {SCAN_BACKENDS}, got {scan_backend!r}")
        if dt_init not in ("random", "constant"):
            raise UserInputError(f"Mamba: dt_init must be 'random' or 'constant', got {dt_init!r}")
        if not 0 < dt_min <= dt_max:
            raise UserInputError(f"Mamba: need 0 < dt_min <= dt_max, got dt_min={dt_min}, dt_max={dt_max}")
        self.d_model = d_model
        self.d_state = d_state
        self.d_conv = d_conv
        self.expand = expand
        self.d_inner = int(expand * d_model)
        self.dt_rank = math.ceil(d_model / 16) if dt_rank == "auto" else int(dt_rank)
        self.scan_backend = scan_backend
        if scan_backend in ("auto", "cuda") and torch.cuda.is_available():
            mamba_ssm_scan_fn()  # looked up here, outside any compiled forward pass

        self.in_proj = nn.Linear(d_model, 2 * self.d_inner, bias=bias)
        self.conv1d = nn.Conv1d(
            self.d_inner, self.d_inner, kernel_size=d_conv, groups=self.d_inner, padding=d_conv - 1, bias=conv_bias
        )
        self.x_proj = nn.Linear(self.d_inner, self.dt_rank + 2 * d_state, bias=False)
        self.dt_proj = nn.Linear(self.dt_rank, self.d_inner, bias=True)

        dt_init_std = self.dt_rank**-0.5 * dt_scale
        if dt_init == "constant":
            nn.init.constant_(self.dt_proj.weight, dt_init_std)
        else:
            nn.init.uniform_(self.dt_proj.weight, -dt_init_std, dt_init_std)
        dt = torch.exp(torch.rand(self.d_inner) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min)).clamp(
            min=dt_init_floor
        )
        with torch.no_grad():
            self.dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))  # inverse of softplus
        self.dt_proj.bias._no_reinit = True

        state_index = torch.arange(1, d_state + 1, dtype=torch.float32)
        self.A_log = nn.Parameter(torch.log(state_index).repeat(self.d_inner, 1))
        self.A_log._no_weight_decay = True
        self.D = nn.Parameter(torch.ones(self.d_inner))
        self.D._no_weight_decay = True

        self.out_proj = nn.Linear(self.d_inner, d_model, bias=bias)

    def forward(self, hidden_states: torch.Tensor) -> torch.Tensor:
        if hidden_states.dim() != 3 or hidden_states.shape[-1] != self.d_model:
            raise UserInputError(
                f"Mamba expects (batch, L, {self.d_model}) tokens, got shape {tuple(hidden_states.shape)}"
            )
        length = hidden_states.shape[1]
        xz = self.in_proj(hidden_states).transpose(1, 2)  # (batch, 2 d_inner, L)
        x, z = xz.chunk(2, dim=1)
        x = F.silu(self.conv1d(x)[..., :length])
        dt, B, C = torch.split(self.x_proj(x.transpose(1, 2)), [self.dt_rank, self.d_state, self.d_state], dim=-1)
        dt = (dt @ self.dt_proj.weight.t()).transpose(1, 2)  # bias enters the scan as delta_bias
        y = selective_scan(
            x,
            dt,
            -torch.exp(self.A_log.float()),
            B.transpose(1, 2),
            C.transpose(1, 2),
            self.D.float(),
            z=z,
            delta_bias=self.dt_proj.bias.float(),
            delta_softplus=True,
            backend=self.scan_backend,
        )
        return self.out_proj(y.transpose(1, 2))
