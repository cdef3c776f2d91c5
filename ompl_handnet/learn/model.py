"""DistanceModel: the learned distance field planners use (same conventions as GroundTruth).

One self-collision network ``q (16) -> d1 (10)`` and one network per hand-object model
``[q_group (4), x (3)] -> distances to the group's bodies``; middle and ring reuse the index
network through their own base frames (see ``object_models`` in the hand description). Group
distances are the minimum over a group's bodies.

numpy in -> numpy out; torch in -> torch out on the input's device. Metres and radians.
Weights are a single safetensors file with the metadata (hand, geometry hash, normalisation
bounds, training command and figures) in its header.
"""
from __future__ import annotations

import contextlib
import copy
import json
import os
import threading
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ..hand import Hand
from ..validation import as_float_array, as_margin, as_radii, check_within_limits
from .networks import DistanceNet, PairNet, architecture, network_from_architecture
from .threads import small_batch_threads

__all__ = ["DistanceModel", "shipped_weights", "check_precision"]

_META_KEY = "ompl_handnet"


def _cpu_has_bf16() -> bool:
    """Whether this CPU has bfloat16 matrix units (AMX-BF16 or AVX512-BF16); read once."""
    global _BF16
    if _BF16 is None:
        try:
            flags = open("/proc/cpuinfo").read()
            _BF16 = " amx_bf16" in flags or " avx512_bf16" in flags
        except OSError:
            _BF16 = False
    return _BF16


_BF16: bool | None = None
_PRECISIONS = ("auto", "float32", "bfloat16")
_F64 = np.dtype(np.float64)


def _compiled():
    """:mod:`.compiled`, imported on first use (numba's import costs ~0.4 s; an import statement
    on every query ~2 µs)."""
    global _COMPILED
    if _COMPILED is None:
        from . import compiled

        _COMPILED = compiled
    return _COMPILED


_COMPILED = None


def _chunk_pool(threads: int):
    """A thread pool of ``threads`` for :meth:`DistanceModel._compiled_chunks` (one per process and
    size: a pool does not survive a fork)."""
    from concurrent.futures import ThreadPoolExecutor

    key = (os.getpid(), threads)
    if key not in _POOLS:
        _POOLS[key] = ThreadPoolExecutor(threads, thread_name_prefix="ompl_handnet-compiled")
    return _POOLS[key]


_POOLS: dict = {}


def _check_metadata(path: Path, text: str) -> dict:
    """The weights file's metadata, checked for what :meth:`DistanceModel.load` reads."""
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: its ompl_handnet metadata is not valid JSON ({e})") from e
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: its ompl_handnet metadata must be a JSON object")
    missing = [k for k in ("hand", "geometry_hash", "nets") if k not in meta]
    if missing:
        raise ValueError(f"{path}: its ompl_handnet metadata lacks {missing}: not a complete DistanceModel weights file")
    nets = meta["nets"]
    if not isinstance(nets, dict) or not all(isinstance(a, dict) and {"d_in", "d_out", "hidden"} <= set(a) for a in nets.values()):
        raise ValueError(f"{path}: metadata 'nets' must map each network to its d_in, d_out and hidden sizes")
    return meta


def check_precision(precision: str) -> str:
    if precision not in _PRECISIONS:
        raise ValueError(f"precision must be 'auto', 'float32' or 'bfloat16', got {precision!r}")
    return precision


def _spheres_or_none(cls, geometry):
    """``cls(geometry)``, or None (logged) when the hand has joints it cannot pose."""
    try:
        return cls(geometry)
    except ValueError as e:
        import logging

        logging.getLogger("ompl_handnet").warning("no pruning by sphere bounds: %s", e)
        return None


def shipped_weights(hand: str) -> Path:
    """Path of the weights shipped inside the package for ``hand``."""
    return Path(__file__).resolve().parent.parent / "weights" / f"{hand}.safetensors"


class ObjectPlan(NamedTuple):
    """One object network and the groups it serves (the loops destructure it in this order)."""

    model: str  #: the object model's name (network ``object.<model>``)
    groups: list  #: the served groups' columns in :attr:`DistanceModel.groups`
    joints: np.ndarray | None  #: (G, J) each served group's joint indices (None: the palm, no joints)
    R: torch.Tensor  #: (G, 3, 3) each group's base rotation
    p: torch.Tensor  #: (G, 3) each group's base origin (m)


class DistanceModel:
    """Learned signed distances of a hand.

    Parameters
    ----------
    hand : Hand
    self_net : PairNet or DistanceNet, 16 -> 10 (columns = ``hand.group_pairs``)
    object_nets : dict model name -> DistanceNet (``[q_group, x] -> body distances``; palm: ``x``)
    metadata : dict stored with the weights
    device : torch device for numpy inputs (default: CUDA if available, else CPU)
    dtype : torch dtype for numpy inputs (default float32). Torch inputs are computed in their own
        floating dtype (float64 in, float64 out) on their own device.
    precision : "auto" (default), "float32" or "bfloat16". bfloat16 runs float32 CPU inputs through
        bfloat16 copies of the layers (AMX / AVX512-BF16 matrix units; the held-out accuracy
        figures are the same, docs/models.md). "auto" uses it for batches of at least
        :attr:`bf16_min_rows` network rows (a pruned state with points counts as two) on CPUs that
        have those units, float32 otherwise, so that
        small batches (OMPL's per-state and per-edge checks) all see the same float32 arithmetic.
    spheres : BodySpheres, optional (default: built from the hand's geometry when first needed)
    prune : bool, default True
        In :meth:`min_distance`, evaluate a point's group network only where the exact lower bound
        of that distance (the bodies' bounding capsules, :class:`~ompl_handnet.bounds.BodySpheres`)
        is below the state's best value known: first each state's row of smallest bound (if below the
        self distance, the upper bound of its minimum), then the rows whose bound is below min(self
        distance, that row's value). The other rows' exact distances are provably above the answer,
        so they cannot be its minimum; where the network predicts such a row closer than the exact
        geometry allows (its error), pruning drops that prediction, so the pruned answer is never
        below the unpruned one and never further above the exact distance than the kept rows' errors
        allow. On the 16-D benchmark scene as 48 points this leaves about 1.5 of 240 rows per state
        (docs/models.md).
    """

    def __init__(self, hand: Hand, self_net: PairNet | DistanceNet, object_nets: dict[str, DistanceNet],
                 metadata: dict | None = None, device: str | torch.device | None = None,
                 dtype: torch.dtype = torch.float32, precision: str = "auto", spheres=None, prune: bool = True):
        from .threads import ensure_limited

        ensure_limited()  # one numpy BLAS thread beside torch's pool (see .threads)
        self.hand = hand
        self._spheres = spheres
        self.prune = prune
        self.metadata = metadata or {}
        missing = [m for m in hand.spec.object_models if m not in object_nets]
        if missing:
            raise ValueError(f"object networks missing for models {missing}")
        self.device = torch.device(device) if device else torch.device("cuda" if torch.cuda.is_available() else "cpu")
        self.dtype = dtype
        self.precision = check_precision(precision)
        self._local = threading.local()  # per-thread arithmetic state: queries never share it
        self.path: Path | None = None  # the weights file, when loaded from one (:meth:`load`)
        self._nets = {"self": self_net.eval(), **{f"object.{k}": v.eval() for k, v in object_nets.items()}}
        for n in self._nets.values():
            n.requires_grad_(False)
        self._on_device: dict[str, dict[str, DistanceNet]] = {}
        self._object_plan: list[ObjectPlan] = []
        for model, served in hand.spec.object_models.items():
            J = np.stack([hand.group_joints[g] for g in served]) if len(hand.group_joints[served[0]]) else None
            T = np.stack([hand.group_base[g] for g in served])
            self._object_plan.append(ObjectPlan(model=model, groups=[hand.groups.index(g) for g in served], joints=J,
                                                R=torch.as_tensor(T[:, :3, :3], dtype=torch.float32),
                                                p=torch.as_tensor(T[:, :3, 3], dtype=torch.float32)))

    # ------------------------------------------------------------------ persistence
    @classmethod
    def load(cls, name_or_path: str | os.PathLike = "allegro_left", hand: Hand | str | None = None,
             device: str | torch.device | None = None, dtype: torch.dtype = torch.float32,
             precision: str = "auto") -> "DistanceModel":
        """Load shipped weights by hand name (``"allegro_left"``) or any weights file.

        Raises ``ValueError`` if the weights were trained for another hand or geometry than ``hand``
        (default: the hand named in the file).
        """
        from safetensors import safe_open

        p = Path(name_or_path)
        if not p.suffix and not p.exists():
            p = shipped_weights(str(name_or_path))
            if not p.exists():
                raise ValueError(f"no shipped weights for {name_or_path!r} (looked for {p})")
        if not p.is_file():
            raise ValueError(f"weights file {p} does not exist")
        try:
            with safe_open(str(p), framework="pt") as f:
                header = f.metadata() or {}
                tensors = {k: f.get_tensor(k) for k in f.keys()}
        except Exception as e:  # safetensors raises its own error types for non-safetensors files
            raise ValueError(f"{p} is not a safetensors weights file: {e}") from e
        if _META_KEY not in header:
            raise ValueError(f"{p} has no ompl_handnet metadata: not a DistanceModel weights file")
        meta = _check_metadata(p, header[_META_KEY])
        bad = [k for k, t in tensors.items() if t.is_floating_point() and not torch.isfinite(t).all()]
        if bad:
            raise ValueError(f"{p} holds NaN or infinite weights (in {', '.join(sorted(bad)[:3])}): a corrupt or diverged file")
        h = hand if isinstance(hand, Hand) else Hand.load(hand or meta["hand"])
        if meta["hand"] != h.name:
            raise ValueError(f"{p} holds weights for hand {meta['hand']!r}, not {h.name!r}")
        from ..geometry import HandGeometry

        geometry = HandGeometry(h)
        current = geometry.hash
        if meta["geometry_hash"] != current:
            raise ValueError(f"{p} was trained on other geometry of {h.name} (hash {meta['geometry_hash'][:12]}, "
                             f"current {current[:12]}): retrain it (docs/models.md)")
        nets = {}
        for key, arch in meta["nets"].items():
            state = {k[len(key) + 1:]: v for k, v in tensors.items() if k.startswith(key + ".")}
            try:
                net = network_from_architecture(arch)
                net.load_state_dict(state)
            except (KeyError, TypeError, ValueError, RuntimeError) as e:  # torch names missing/unexpected tensors
                raise ValueError(f"{p}: network {key!r} does not match its metadata: {e}") from e
            nets[key] = net
        if "self" not in nets:
            raise ValueError(f"{p} has no self-collision network ('self' in its metadata)")
        objects = {k.split(".", 1)[1]: v for k, v in nets.items() if k.startswith("object.")}
        from ..bounds import BodySpheres

        spheres = _spheres_or_none(BodySpheres, geometry)
        model = cls(h, nets["self"], objects, meta, device, dtype, precision, spheres=spheres, prune=spheres is not None)
        model.path = p
        return model

    def save(self, path: str | os.PathLike, metadata: dict | None = None) -> Path:
        """Write the weights and metadata (merged with ``metadata``) to a safetensors file."""
        from safetensors.torch import save_file

        from ..geometry import HandGeometry

        meta = {**self.metadata, **(metadata or {})}
        meta["hand"] = self.hand.name
        meta["geometry_hash"] = HandGeometry(self.hand).hash
        meta["nets"] = {k: architecture(n) for k, n in self._nets.items()}
        meta["bounds"] = {k: {"in_center": n.in_center.tolist(), "in_scale": n.in_scale.tolist(),
                              "out_up": n.out_up.tolist(), "out_low": n.out_low.tolist()}
                          for k, n in self._nets.items()}
        tensors = {f"{k}.{name}": t.detach().cpu().contiguous() for k, n in self._nets.items()
                   for name, t in n.state_dict().items()}
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_file(tensors, str(path), metadata={_META_KEY: json.dumps(meta)})
        path.chmod(0o644)  # safetensors creates the file owner-only; weights are shared data
        self.metadata = meta
        self.path = path
        return path

    # ------------------------------------------------------------------ properties
    @property
    def networks(self) -> dict:
        """The networks as loaded, by name: ``"self"`` and ``"object.<model>"`` (torch modules, eval
        mode; :meth:`nets` gives them on a device and dtype)."""
        return self._nets

    @property
    def groups(self) -> list[str]:
        return self.hand.groups

    @property
    def group_pairs(self) -> list[tuple[str, str]]:
        return self.hand.group_pairs

    @property
    def spheres(self):
        """The :class:`~ompl_handnet.bounds.BodySpheres` used for pruning (built on first use), or
        None for a hand it cannot describe (then pruning is off, with a warning)."""
        if self._spheres is None and self.prune:
            from ..bounds import BodySpheres
            from ..geometry import HandGeometry

            self._spheres = _spheres_or_none(BodySpheres, HandGeometry(self.hand))
            self.prune = self._spheres is not None
        return self._spheres

    @property
    def safety_margin(self) -> float | None:
        """Calibrated margin (m): the smallest d_safe with held-out FP <= 0.01 % (from evaluation)."""
        return self.metadata.get("safety_margin")

    def nets(self, device: torch.device | None = None, dtype: torch.dtype | None = None) -> dict[str, DistanceNet]:
        """The networks on ``device`` in ``dtype`` (copies cached per device and dtype); inside
        :meth:`precision_scope`'s bfloat16 context, copies whose layers are bfloat16."""
        device, dtype = device or self.device, dtype or self.dtype
        bf16 = self._bf16_active and dtype == torch.float32
        key = f"{device}/{dtype}/{'bf16' if bf16 else ''}"
        if key not in self._on_device:
            import copy

            with torch.inference_mode(False):  # copies made inside inference mode could not be differentiated
                nets = {k: copy.deepcopy(n).to(device=device, dtype=dtype) for k, n in self._nets.items()}
                if bf16:
                    nets = {k: n.with_layer_dtype(torch.bfloat16) for k, n in nets.items()}
                self._on_device[key] = nets
        return self._on_device[key]

    # ------------------------------------------------------------------ input handling
    def _q(self, Q):
        """-> (float32 tensor (B, dof) on the compute device, single, numpy_out, out_device)."""
        if isinstance(Q, torch.Tensor):
            if Q.ndim not in (1, 2) or Q.shape[-1] != self.hand.dof:
                raise ValueError(f"q must have shape ({self.hand.dof},) or (B, {self.hand.dof}), got {tuple(Q.shape)}")
            if not torch.isfinite(Q).all():
                raise ValueError("q contains NaN or inf")
            single = Q.ndim == 1
            dt = Q.dtype if Q.dtype.is_floating_point else self.dtype
            return (Q[None] if single else Q).to(dt), single, False, Q.device
        q, single = self.hand.check_q(Q)
        return torch.as_tensor(q, dtype=self.dtype, device=self.device), single, True, None

    def _check_limits(self, q) -> None:
        """:attr:`limit_tolerance` policy, after the shapes were checked (numpy or torch ``(B, dof)``)."""
        if isinstance(q, torch.Tensor):
            lo = torch.as_tensor(self.hand.lower - self.limit_tolerance, dtype=q.dtype, device=q.device)
            hi = torch.as_tensor(self.hand.upper + self.limit_tolerance, dtype=q.dtype, device=q.device)
            if not ((q < lo) | (q > hi)).any():  # one sync; a message is built on the CPU
                return
            q = q.detach().cpu().double().numpy()
        check_within_limits(q, self.hand.lower, self.hand.upper, self.hand.joint_names, self.limit_tolerance)

    def _x(self, X, q: torch.Tensor) -> torch.Tensor:
        B = len(q)
        if isinstance(X, torch.Tensor):
            x = X.to(device=q.device, dtype=q.dtype)
        else:
            x = torch.as_tensor(np.array(as_float_array(X, "X")), dtype=q.dtype, device=q.device)
        if x.ndim == 1 and x.shape == (3,):
            x = x[None]
        if not torch.isfinite(x).all():  # before expanding: shared points are checked once
            raise ValueError("X contains NaN or inf")
        if x.ndim == 2 and x.shape[1] == 3:
            x = x.expand(B, *x.shape)
        if x.ndim != 3 or x.shape[2] != 3 or x.shape[0] != B:
            raise ValueError(f"X must have shape (N, 3) or ({B}, N, 3), got {tuple(x.shape)}")
        return x

    # ------------------------------------------------------------------ core (torch)
    def _self(self, q: torch.Tensor) -> torch.Tensor:
        return self.nets(q.device, q.dtype)["self"](q)

    def _points(self, q: torch.Tensor, x: torch.Tensor, keep: torch.Tensor | None = None) -> torch.Tensor:
        """(B, dof), (B, N, 3) -> (B, N, G) group distances; with ``keep`` (B, N, G) bool, only those
        entries are evaluated (the others are +inf)."""
        B, N = x.shape[:2]
        nets = self.nets(q.device, q.dtype)
        if keep is not None:
            out = torch.full((B, N, len(self.hand.groups)), torch.inf, dtype=q.dtype, device=q.device)
            for model, group_idx, J, R, p in self._object_plan:
                b, n, k = torch.nonzero(keep[:, :, group_idx], as_tuple=True)
                if len(b) == 0:
                    continue
                g = torch.as_tensor(group_idx, device=q.device)[k]
                out[b, n, g] = nets[f"object.{model}"](self._inputs(q, x, b, n, k, J, R, p)).amin(dim=-1).to(q.dtype)
            return out
        cols: list[torch.Tensor | None] = [None] * len(self.hand.groups)
        for model, group_idx, J, R, p in self._object_plan:
            R, p = R.to(x.device, x.dtype), p.to(x.device, x.dtype)
            # every group served by this model in one batched call: x in each group's base frame
            xb = torch.einsum("gji,gbnj->gbni", R, x[None] - p[:, None, None, :])  # R^T (x - p), (G, B, N, 3)
            if J is None:
                inp = xb
            else:
                qg = q[:, torch.as_tensor(J, device=q.device)].permute(1, 0, 2)  # (G, B, J)
                inp = torch.cat([qg[:, :, None, :].expand(-1, -1, N, -1), xb], dim=-1)
            d = nets[f"object.{model}"](inp).amin(dim=-1)  # minimum over the group's bodies, (G, B, N)
            for k, g in enumerate(group_idx):
                cols[g] = d[k]
        return torch.stack(cols, dim=-1)

    def _pruned_points(self, q, x, r, lb, d_self):
        """Point rows' distances ``(B, N, G)`` minus the radii ``r``, +inf where skipped. With bounds
        ``lb``, a row is evaluated where its exact lower bound is below the state's best value so far:
        first each state's row of smallest bound (if below ``d_self``), then the rows whose bound is
        below min(d_self, that row's value). (:func:`.compiled._field` does the same.)"""
        sub = (lambda t: t) if r is None else (lambda t: t - r[None, :, None])
        if lb is None:
            dp = sub(self._points(q, x).to(q.dtype))
            if self._skip_groups is not None:
                dp[..., torch.as_tensor(self._skip_groups, device=dp.device)] = torch.inf
            return dp
        B = len(q)
        flat = torch.where(lb < d_self[:, None, None], lb, torch.inf).flatten(1)
        low, first = flat.min(dim=1)
        has = torch.isfinite(low)
        sel = torch.zeros_like(flat, dtype=torch.bool)
        sel[torch.arange(B, device=q.device)[has], first[has]] = True
        sel = sel.view_as(lb)
        dp = sub(self._points(q, x, sel).to(q.dtype))
        thr = torch.minimum(d_self, dp.flatten(1).amin(dim=1))
        rest = (lb < thr[:, None, None]) & ~sel
        if rest.any():
            dp = torch.minimum(dp, sub(self._points(q, x, rest).to(q.dtype)))
        return dp

    @staticmethod
    def _inputs(q, x, b, n, k, J, R, p):
        """Object-network inputs of rows (state b, point n, served group k): ``[q_group, R^T (x - p)]``
        (torch; :func:`.compiled._group_inputs` is the compiled twin)."""
        R, p = R.to(x.device, x.dtype)[k], p.to(x.device, x.dtype)[k]
        xb = ((x[b, n] - p)[:, None, :] @ R)[:, 0]
        return xb if J is None else torch.cat([q[b[:, None], torch.as_tensor(J, device=q.device)[k]], xb], dim=-1)

    def _lower_bounds(self, q, X, radii):
        """Exact lower bounds ``(B, N, G)`` of the point distances, numpy or torch like ``q`` (None
        when pruning is off); +inf for the groups whose rows are left out (:meth:`excluding`)."""
        spheres = self.spheres if self.prune else None
        if spheres is None:
            return None
        lb = spheres.point_lower_bounds(q, X, radii)
        if self._skip_groups is not None:
            lb[..., torch.as_tensor(self._skip_groups, device=lb.device) if isinstance(lb, torch.Tensor) else self._skip_groups] = np.inf
        return lb

    # ------------------------------------------------------------------ rows left out
    _skip_pairs: np.ndarray | None = None  # (P,) bool: self columns left out
    _skip_groups: np.ndarray | None = None  # (G,) bool: groups whose point rows are left out

    def excluding(self, groups) -> "DistanceModel":
        """A view of this model (the same networks) whose :meth:`min_distance` and :meth:`is_free`
        leave out the rows that depend only on ``groups`` (names in :attr:`groups`): the self pairs
        of two of them and their point rows (+inf where every row is left out).

        What a validity checker of a joint subspace needs: where no active joint moves a group, its
        rows are constant over the whole space, so the exact geometry decides them once instead
        (:meth:`HandValidityChecker.decide_frozen_exactly
        <ompl_handnet.planning.validity.HandValidityChecker.decide_frozen_exactly>`). The per-column
        queries (:meth:`self_distances`, :meth:`point_distances`) are the model's. Views are cached
        per set of groups; an empty set is the model itself."""
        names = [groups] if isinstance(groups, str) else list(groups)
        unknown = [g for g in names if g not in self.hand.groups]
        if unknown:
            raise ValueError(f"unknown groups {unknown}; the hand's groups are {self.hand.groups}")
        key = frozenset(names)
        if not key:
            return self
        views = self.__dict__.setdefault("_views", {})
        if key not in views:
            view = copy.copy(self)
            view._views = {}
            view._packed_field = None  # packed anew, with the rows left out
            view._skip_groups = np.array([g in key for g in self.hand.groups])
            view._skip_pairs = np.array([a in key and b in key for a, b in self.hand.group_pairs])
            views[key] = view
        return views[key]

    def _self_min(self, q: torch.Tensor, grad: bool):
        """Each state's smallest self column (left-out pairs excluded) ``(B,)``, and with ``grad`` its
        gradient ``(B, dof)``."""
        skip = None if self._skip_pairs is None else torch.as_tensor(self._skip_pairs, device=q.device)
        if not grad:
            d = self._self(q).to(q.dtype)
            return (d if skip is None else d.masked_fill(skip, torch.inf)).amin(dim=1)
        net = self.nets(q.device, q.dtype)["self"]
        if skip is None:
            d_pairs, _, gq = net.value_and_input_grad(q)
        else:  # the gradient of the smallest column that is kept
            select = self._self(q).to(q.dtype).masked_fill(skip, torch.inf).argmin(dim=1)
            d_pairs, _, gq = net.value_and_input_grad(q, select)
            d_pairs = d_pairs.masked_fill(skip, torch.inf)
        return d_pairs.amin(dim=1), gq

    # ------------------------------------------------------------------ public API
    def self_distances(self, Q):
        """``(B, 10)`` predicted signed group-pair distances (m), columns = :attr:`group_pairs`."""
        q, single, to_np, dev = self._q(Q)
        self._check_limits(q)
        if len(q) == 0:
            return self._out(q.new_zeros((0, len(self.group_pairs))), single, to_np, dev)
        with torch.inference_mode(), self.precision_scope(q, len(q)):
            d = self._self(q).to(q.dtype)
        return self._out(d, single, to_np, dev)

    def point_distances(self, Q, X):
        """``(B, N, 5)`` predicted signed point-to-group distances (m), columns = :attr:`groups`."""
        q, single, to_np, dev = self._q(Q)
        x = self._x(X, q)
        self._check_limits(q)
        with torch.inference_mode(), self.precision_scope(q, len(q) * x.shape[1] * len(self.groups)):
            empty = x.shape[1] == 0 or len(q) == 0
            d = x.new_empty((len(q), x.shape[1], len(self.groups))) if empty else self._points(q, x).to(q.dtype)
        return self._out(d, single, to_np, dev)

    def min_distance(self, Q, X=None, grad: bool = False, radii=None, precision: str | None = None):
        """The paper's d_min ``(B,)``; with ``grad``, also ∂d/∂q ``(B, 16)`` (m/rad) and ∂d/∂x ``(B, N, 3)``.

        ``radii`` ``(N,)`` (m) makes the points spheres: their distances minus the radius.
        ``precision`` overrides the model's precision for this call ("float32", "bfloat16", "auto").

        ∂d/∂x is ``None`` when ``X`` is None; only the point that attains the minimum has a non-zero
        row. Gradients are with respect to the raw joint angles and raw points (every normalisation
        is inside the networks).

        Gradients are back-propagated by hand (no autograd graph) and only through the network
        output that attains each row's minimum: the self network's in the same pass as its values,
        an object network's only for the rows whose minimum is one of its points.

        With :attr:`prune`, a point's group network runs only where the exact capsule bound of that
        distance is below the state's best value (the others cannot be the minimum). numpy inputs
        of up to :attr:`compiled_max_rows` states (pruned) run as one compiled call (:mod:`.compiled`),
        gradients included, with the torch path's float32 network arithmetic.
        """
        out = self._compiled_query(Q, X, grad, radii, precision)
        if out is not None:
            return out
        with small_batch_threads(len(Q) if np.ndim(Q) == 2 else 1):  # one torch thread for planner-sized batches
            return self._min_distance(Q, X, grad, radii, precision)

    def is_free(self, Q, X=None, d_safe: float = 0.0, radii=None, precision: str | None = None):
        """Whether ``d_min > d_safe`` (m, a finite margin >= 0): a bool for one state ``(16,)``, else ``(B,)`` bool (numpy,
        or torch on the input's device). What a validity checker asks, decided with early exits.

        A state's work ends at its first network value at or below ``d_safe`` (the other pair
        networks and point rows cannot make it free), and with :attr:`prune` a point row runs only
        where its exact capsule bound is at most ``d_safe``: above it the exact geometry itself
        proves that point clear. So the answer is ``min_distance(...) > d_safe`` except where a
        network row would undershoot its exact bound to below ``d_safe``: there it is the exact
        geometry's "free" (measured by ``benchmarks/decision_agreement.py``).
        """
        stop = as_margin(d_safe, "d_safe")
        out = self._compiled_query(Q, X, False, radii, precision, stop)
        if out is None:
            with small_batch_threads(len(Q) if np.ndim(Q) == 2 else 1):
                out = self._min_distance(Q, X, False, radii, precision, stop)
        free = out > stop
        return bool(free) if isinstance(free, np.bool_) else free  # one numpy state: a Python bool

    def _free_one(self, q: np.ndarray, X3: np.ndarray | None, radii: np.ndarray | None, stop: float) -> bool | None:
        """:meth:`is_free` of one state in float32, for a validity checker's per-state call, without the
        argument checks (the checker prepared the arrays; the compiled call still checks the values):
        ``q`` ``(dof,)``, ``X3`` ``(1, N, 3)`` or None, ``radii`` ``(N,)`` or None, all float64
        C-contiguous, ``stop`` a float (m). None where :meth:`is_free` must answer (bad values, huge clouds)."""
        if X3 is not None and X3.shape[1] * len(self.hand.groups) > self.compiled_max_entries:
            return None
        out = _compiled().field_min_distance(self._packed, q.reshape(1, -1), X3, radii, False,
                                             self.prune and self.spheres is not None, self.limit_tolerance, stop)
        return None if type(out) is int else bool(out[0] > stop)

    def _compiled_query(self, Q, X, grad: bool, radii, precision: str | None, stop: float | None = None):
        """:meth:`min_distance`'s fast path: float64 numpy arrays of the right shapes in a planner-sized
        batch, checked (finite, limits, radii) and computed in one compiled call. None when the general
        path must run: other types or shapes, big batches, bfloat16, or bad values (which it names)."""
        # one state's whole query costs ~20 µs: every check here is a plain attribute test (a
        # numpy call or an import statement costs 0.3-2 µs)
        if type(Q) is not np.ndarray or Q.dtype != _F64 or not Q.flags.carray:
            return None
        if Q.ndim == 1:
            single, B = True, 1
        elif Q.ndim == 2:
            single, B = False, Q.shape[0]
        else:
            return None
        if Q.shape[-1] != self.hand.dof:
            return None
        if precision is None:
            if self.precision == "bfloat16":
                return None
        elif precision not in _PRECISIONS or precision == "bfloat16":
            return None
        N = 0
        if X is not None:
            if type(X) is not np.ndarray or X.dtype != _F64 or not X.flags.carray or X.shape[-1] != 3 or not (
                    X.ndim == 2 or (X.ndim == 3 and X.shape[0] == B)):
                return None
            N = X.shape[-2]
            if radii is not None and (type(radii) is not np.ndarray or radii.dtype != _F64 or radii.shape != (N,)
                                      or not radii.flags.carray):
                return None
        prune, rows = self._compiled_rows(N)
        if B == 0:
            return None
        G = len(self.hand.groups)
        if B * rows > self.compiled_max_rows or B * N * G > self.compiled_max_entries:  # fits_one_compiled_call, inline (hot path)
            if single or self.compiled_max_rows <= 0 or not self._compiled_beats_torch(precision, B * (2 if prune and N else rows)):
                return None
            step = max(1, min(self.compiled_max_rows // rows, self.compiled_max_entries // max(N * G, 1)))
            return self._compiled_chunks(Q, X, radii, grad, prune, stop, step)
        # C-contiguous, aligned and writeable (carray): any other layout would compile anew
        out = _compiled().field_min_distance(self._packed, Q.reshape(1, -1) if single else Q, X, radii, grad, prune,
                                             self.limit_tolerance, stop)
        if type(out) is int:
            return None  # a value the general path's checks name
        if not single:
            return out
        if not grad:
            return float(out[0])
        return float(out[0][0]), out[1][0], None if out[2] is None else out[2][0]

    def _compiled_rows(self, n_points: int) -> tuple[bool, int]:
        """``(prune, network rows per state)`` of a compiled query with ``n_points`` obstacle points
        (pruned: about one row)."""
        prune = self.prune and self.spheres is not None
        return prune, 1 if prune else 1 + len(self.hand.groups) * n_points

    def fits_one_compiled_call(self, batch: int, n_points: int) -> bool:
        """Whether a query of ``batch`` states and ``n_points`` points runs as one compiled call
        (within :attr:`compiled_max_rows` rows and :attr:`compiled_max_entries` point entries); larger
        ones run in chunks or through torch."""
        _, rows = self._compiled_rows(n_points)
        return batch * rows <= self.compiled_max_rows and batch * n_points * len(self.hand.groups) <= self.compiled_max_entries

    def _compiled_beats_torch(self, precision: str | None, rows: int) -> bool:
        """Whether a big numpy batch runs faster as compiled chunks than through torch: on a CPU model
        unless bfloat16 would be used (AMX or AVX512-BF16 and "auto" at ``rows`` network rows).
        Measured: 10,000 states + 1 point took 62 ms in compiled chunks against 154 ms in torch float32
        (2 threads; 76 / 167 ms with gradients; AMD EPYC with AVX2, 2026-12-21)."""
        if self.device.type != "cpu":
            return False
        precision = precision or self.precision
        return not (precision == "auto" and _cpu_has_bf16() and rows >= self.bf16_min_rows)

    def _compiled_chunks(self, Q, X, radii, grad: bool, prune: bool, stop, step: int):
        """A big batch as compiled calls of ``step`` states, spread over torch's intra-op thread count
        (the kernels release the GIL); the results concatenated. None if a chunk reports a bad value."""
        f, comp = self._packed, _compiled()
        per_state_x = X is not None and X.ndim == 3
        parts = [(Q[s : s + step], X[s : s + step] if per_state_x else X) for s in range(0, len(Q), step)]
        run = lambda part: comp.field_min_distance(f, part[0], part[1], radii, grad, prune, self.limit_tolerance, stop)
        threads = min(torch.get_num_threads(), len(parts))
        outs = list(_chunk_pool(threads).map(run, parts)) if threads > 1 else [run(p) for p in parts]
        if any(type(o) is int for o in outs):
            return None
        if not grad:
            return np.concatenate(outs)
        return (np.concatenate([o[0] for o in outs]), np.concatenate([o[1] for o in outs]),
                None if X is None else np.concatenate([o[2] for o in outs]))

    def _min_distance(self, Q, X, grad: bool, radii, precision: str | None, stop: float | None = None):
        precision = self.precision if precision is None else check_precision(precision)  # never stored: threads share the model
        if not isinstance(Q, torch.Tensor) and not isinstance(X, torch.Tensor):
            qn, single = self.hand.check_q(Q)
            Xn = None if X is None else self._np_points(X, len(qn))
            n_pts = 0 if Xn is None else Xn.shape[1]
            radii = None if radii is None or Xn is None else as_radii(radii, n_pts)
            self._check_limits(qn)
            if len(qn) == 0:  # an empty batch: empty results of the right shapes
                return self._empty(len(qn), n_pts if X is not None else None, grad)
            # checked now: the compiled call takes them when the batch is planner-sized (else torch below)
            shared = X is not None and np.ndim(X) == 2  # (N, 3): not copied per state
            plain = lambda a: None if a is None else np.require(a, np.float64, "CAW")  # the layout compiled for
            out = self._compiled_query(plain(qn[0] if single else qn), plain(X if shared else Xn), grad,
                                       plain(radii), precision, stop)
            if out is not None:
                return out
        q, single, to_np, dev = self._q(Q)
        x = None if X is None else self._x(X, q)
        if x is not None and radii is not None:
            radii = as_radii(radii.detach().cpu().numpy() if isinstance(radii, torch.Tensor) else radii, x.shape[1])
        self._check_limits(q)
        if len(q) == 0:
            out = self._empty(0, None if x is None else x.shape[1], grad)
            if not grad:
                return self._out(torch.as_tensor(out, dtype=q.dtype), single, to_np, dev)
            return tuple(None if a is None else self._out(torch.as_tensor(a, dtype=q.dtype), single, to_np, dev)
                         for a in out)
        has_pts = x is not None and x.shape[1] > 0
        G = len(self.hand.groups)
        r = None
        if has_pts and radii is not None:
            r = torch.as_tensor(radii, dtype=q.dtype, device=q.device)
        # exact lower bounds of the point distances, in q's dtype on its device (None: no pruning)
        lb = self._lower_bounds(q, X if isinstance(X, np.ndarray) and X.ndim == 2 else x, radii) if has_pts else None
        if lb is not None and stop is not None:  # a decision query: rows bounded above stop are clear
            lb = torch.where(lb <= stop, lb, torch.inf)
        # network rows, for "auto" precision: pruned, a state costs about two (its self row and the few
        # point rows left); bfloat16 only pays from ~8,192 (smaller batches ran slower than float32)
        rows = len(q) * (2 if lb is not None else 1 + (x.shape[1] * G if has_pts else 0))
        with torch.inference_mode(), self.precision_scope(q, rows, precision):
            if grad:  # self net: value and the gradient of each row's minimum in one pass
                d, gq = self._self_min(q, True)
            else:
                d = self._self_min(q, False)
            if has_pts:
                dp = self._pruned_points(q, x, r, lb, d).flatten(1)  # (B, N * G)
                p_min, p_arg = dp.min(dim=1)
                win_pts = p_min < d
                d = torch.minimum(d, p_min)
            if not grad:
                return self._out(d.to(q.dtype), single, to_np, dev)
            gx = torch.zeros_like(x) if x is not None else None
            if has_pts and win_pts.any():
                # rows whose minimum is a point: the gradient of that point's group network only
                gq = gq.clone()
                n_idx, g_idx = torch.div(p_arg, G, rounding_mode="floor"), p_arg % G
                for model, group_idx, J, R, p in self._object_plan:  # one batched call per model
                    k_of = torch.full((G,), -1, dtype=torch.long, device=q.device)
                    k_of[torch.as_tensor(group_idx, device=q.device)] = torch.arange(len(group_idx), device=q.device)
                    b = torch.nonzero(win_pts & (k_of[g_idx] >= 0))[:, 0]
                    if len(b) == 0:
                        continue
                    k = k_of[g_idx[b]]
                    _, _, gi = self.nets(q.device, q.dtype)[f"object.{model}"].value_and_input_grad(
                        self._inputs(q, x, b, n_idx[b], k, J, R, p))
                    gq[b] = 0.0
                    if J is not None:
                        gq[b[:, None], torch.as_tensor(J, device=q.device)[k]] = gi[:, : J.shape[1]].to(gq.dtype)
                    Rk = R.to(x.device, x.dtype)[k]
                    gx[b, n_idx[b]] = (Rk @ gi[:, -3:, None].to(gx.dtype))[:, :, 0]  # ∂d/∂x = R ∂d/∂x_base
        return (self._out(d.to(q.dtype), single, to_np, dev), self._out(gq, single, to_np, dev),
                None if gx is None else self._out(gx, single, to_np, dev))

    # ------------------------------------------------------------------ small-batch compiled path
    #: numpy inputs of at most this many states (pruned; unpruned: network rows, 1 + 5 per point) go
    #: through one compiled call (:mod:`.compiled`): torch's per-operation overhead (~10 µs) dominates
    #: planner-sized batches. Crossover measured by ``benchmarks/query_speed.py --small``
    #: (docs/models.md, "Small batches"): compiled is faster at every size up to 4,096 states.
    #: Bigger numpy batches on a CPU model run as compiled chunks of this size, over torch's thread
    #: count, unless bfloat16 takes them (:meth:`_compiled_beats_torch`); 0 sends every query to torch.
    compiled_max_rows = 4096
    #: ... and at most this many (state, point, group) entries: the compiled call keeps a float64
    #: bound and a float32 distance per entry (2**21: 25 MB)
    compiled_max_entries = 2**21
    #: configurations further than this outside the joint limits (rad) are refused with a ValueError:
    #: the networks were trained inside the limits and extrapolate without bound beyond them (at
    #: 1e6 rad: -63 km). Up to 0.1 rad outside, the error against the exact distance is that inside
    #: (400 states, one joint out: median 0.48 mm, 95th percentile 3.1 mm; inside 0.41 / 2.8 mm).
    limit_tolerance = 0.1
    #: "auto" precision: batches with at least this many network rows run in bfloat16 (if supported)
    bf16_min_rows = 8192

    @property
    def _packed(self):
        """The networks, object plan and pruning spheres packed for :mod:`.compiled` (built once)."""
        if getattr(self, "_packed_field", None) is None:
            from .compiled import pack_field

            plan = [(m, np.asarray(gi), J, R.numpy(), p.numpy()) for m, gi, J, R, p in self._object_plan]
            spheres = self.spheres if self.prune else self._spheres  # pruning can be switched on later
            self._packed_field = pack_field(self._nets, plan, self.hand.groups,
                                            None if spheres is None else spheres.kinematics(), self.hand.lower,
                                            self.hand.upper, self._skip_pairs, self._skip_groups)
        return self._packed_field

    @staticmethod
    def _np_points(X, B: int) -> np.ndarray:
        from ..validation import as_points

        return as_points(X, B)

    @property
    def _bf16_active(self) -> bool:
        """Whether this thread is inside a bfloat16 :meth:`precision_scope` context."""
        return getattr(self._local, "bf16", False)

    @contextlib.contextmanager
    def precision_scope(self, q: torch.Tensor, rows: int | None = None, precision: str | None = None):
        """Within this context (this thread only), float32 CPU inputs run through bfloat16 layers when
        ``precision`` (default: the model's) asks for it (normalisation, frame changes and outputs
        stay float32)."""
        precision = precision or self.precision
        use = precision == "bfloat16" or (
            precision == "auto" and _cpu_has_bf16() and rows is not None and rows >= self.bf16_min_rows)
        use = use and q.device.type == "cpu" and q.dtype == torch.float32
        prev, self._local.bf16 = self._bf16_active, use
        try:
            yield
        finally:
            self._local.bf16 = prev

    def _empty(self, B: int, n_points: int | None, grad: bool):
        """:meth:`min_distance`'s result for an empty batch (numpy)."""
        d = np.zeros(B)
        if not grad:
            return d
        return d, np.zeros((B, self.hand.dof)), None if n_points is None else np.zeros((B, n_points, 3))

    @staticmethod
    def _out(t: torch.Tensor, single: bool, to_np: bool, dev):
        t = t[0] if single else t
        if to_np:
            a = t.detach().cpu().numpy().astype(np.float64)
            return float(a) if a.ndim == 0 else a
        return t.to(dev)
