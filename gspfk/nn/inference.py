"""CPU inference backends for trained models: ONNX Runtime (the default ``predict`` path of shipped
weights) and a frozen TorchScript snapshot.

``onnxruntime_network(model)`` exports the eval-mode network to ONNX (in memory, once per set of
weights: the export is keyed on the parameters' storage and version counters, so training or
``load_state_dict`` afterwards triggers a fresh export) and runs it in an ONNX Runtime session with
as many intra-op threads as torch has at the call. On 2 CPU cores it ran GCT-FKP's network on 4000
poses in ~350-375 ms where eager torch took ~400-500, and beside a busy process in ~500 ms where
eager torch took ~1500 (``python -m benchmarks.bench_inference``). A model uses it from
``predict`` when ``model.inference_backend == "onnxruntime"`` (what ``gspfk.load_pretrained``
sets where onnxruntime is installed); a failed export warns once and falls back to eager.

``freeze_for_inference(model)`` traces the eval-mode network on one chunk, freezes it (weights become
constants) and lets ``torch.jit.optimize_for_inference`` fuse it (oneDNN on CPUs): about 20% faster
than eager for GCT-FKP at batch 4000 on 2 CPU cores (``python -m benchmarks.bench_models``). The
result keeps the model contract (``predict``) and is a **snapshot**: weights changed afterwards are
not seen; freeze again after training or loading.
"""

from __future__ import annotations

import functools
import importlib.util
import io
import warnings
import weakref

import torch

from ..ik import Pose
from .base import PoseRegressor

__all__ = ["FrozenModel", "freeze_for_inference", "onnxruntime_available", "onnxruntime_network"]

#: ONNX Runtime's worker threads spin-wait for work by default. Beside a process that keeps one of
#: 2 cores busy that made GCT-FKP's 4000 poses take 940 ms instead of 506 with spinning off; on a
#: quiet machine spinning gains ~6% (352 vs 375 ms). Off: no 2x cliff on a busy laptop.
ORT_ALLOW_SPINNING = False


@functools.cache
def onnxruntime_available() -> bool:
    """``onnxruntime`` and ``onnx`` (torch's exporter needs it) are installed (looked up once)."""
    return all(importlib.util.find_spec(m) is not None for m in ("onnxruntime", "onnx"))


def _example_input(model: PoseRegressor, n: int) -> torch.Tensor:
    """The network input for ``n`` copies of the home legs: what the exporters trace."""
    return model.encode(model.geometry.to(device=model.device).home_leg_lengths_mm.expand(n, 6))


def _weights_key(model: torch.nn.Module) -> tuple:
    return tuple((t.data_ptr(), t._version, t.dtype) for t in (*model.parameters(), *model.buffers()))


class _OrtNetwork:
    """``network(x) -> raw outputs`` of ``model.forward``, through ONNX Runtime sessions (one per
    thread count) on one in-memory export."""

    def __init__(self, model: PoseRegressor):
        example = _example_input(model, 8)
        was_training = model.training
        model.eval()
        try:
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the exporter's deprecation and tracer notes
                ref = model(example)
                self.is_tuple = isinstance(ref, (tuple, list))
                n_out = len(ref) if self.is_tuple else 1
                names = [f"out{i}" for i in range(n_out)]
                buf = io.BytesIO()
                torch.onnx.export(
                    model, (example,), buf, input_names=["x"], output_names=names,
                    dynamic_axes={"x": {0: "batch"}, **{k: {0: "batch"} for k in names}},
                    dynamo=False, opset_version=17,
                )  # fmt: skip
        finally:
            model.train(was_training)
        self.onnx = buf.getvalue()
        self.key = _weights_key(model)
        self.sessions = {}
        # the export must reproduce the eager network: checked once, on the example
        out = self(example)
        for a, b in zip(out if self.is_tuple else (out,), ref if self.is_tuple else (ref,), strict=True):
            if a.shape != b.shape or not torch.allclose(a, b, rtol=1e-3, atol=1e-4):
                raise RuntimeError("the ONNX export does not reproduce the eager network")

    def session(self):
        import onnxruntime as ort

        threads = torch.get_num_threads()
        if threads not in self.sessions:
            so = ort.SessionOptions()
            so.intra_op_num_threads = threads
            so.inter_op_num_threads = 1
            so.add_session_config_entry("session.intra_op.allow_spinning", "1" if ORT_ALLOW_SPINNING else "0")
            so.log_severity_level = 3
            self.sessions[threads] = ort.InferenceSession(self.onnx, so, providers=["CPUExecutionProvider"])
        return self.sessions[threads]

    def __call__(self, x: torch.Tensor):
        out = self.session().run(None, {"x": x.detach().contiguous().numpy()})
        out = tuple(torch.from_numpy(o) for o in out)
        return out if self.is_tuple else out[0]


#: model -> its export and sessions; outside the module's ``__dict__`` so that ``copy.deepcopy``,
#: pickling and weight averaging never meet an ONNX Runtime session
_ORT_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def onnxruntime_network(model: PoseRegressor):
    """The network of ``model`` as an ONNX Runtime callable, exported on first use and again
    whenever the weights change; ``model`` itself (eager) where that cannot be done: not a float32
    CPU model, onnxruntime missing, or a failed export (warned once per model).

    Args:
        model: a :class:`~gspfk.nn.base.PoseRegressor`.

    Returns:
        A callable ``network(x) -> raw outputs``, as ``model.forward``.
    """
    if model.device.type != "cpu" or model.dtype != torch.float32 or not onnxruntime_available():
        return model
    cached = _ORT_CACHE.get(model)
    if cached is not None and cached.key == _weights_key(model):
        return cached
    try:
        net = _OrtNetwork(model)
    except Exception as e:  # noqa: BLE001 - any exporter or runtime failure means: stay eager
        warnings.warn(f"ONNX Runtime inference unavailable for {type(model).__name__} ({e}); using eager torch",
                      RuntimeWarning, stacklevel=3)  # fmt: skip
        model.inference_backend = "eager"
        return model
    _ORT_CACHE[model] = net
    return net


class FrozenModel:
    """``predict`` of a :class:`~gspfk.nn.base.PoseRegressor` through a frozen TorchScript network."""

    def __init__(self, model: PoseRegressor, scripted, chunk: int):
        self.model, self.scripted, self.chunk = model, scripted, chunk

    def predict(self, leg_lengths_mm: torch.Tensor, batch_size: int | None = None) -> Pose:
        """As :meth:`gspfk.nn.base.PoseRegressor.predict`, in chunks of ``chunk`` poses by default."""
        return self.model._predict(leg_lengths_mm, batch_size or self.chunk, self.scripted)

    def __repr__(self) -> str:
        return f"FrozenModel({type(self.model).__name__}, chunk={self.chunk})"


def freeze_for_inference(model: PoseRegressor, chunk: int | None = None) -> FrozenModel:
    """Freeze ``model`` (put in eval mode) for CPU batch inference.

    Args:
        model: a :class:`~gspfk.nn.base.PoseRegressor`.
        chunk: poses per call of the frozen graph (default: the model's ``inference_chunk``;
            cache-sized chunks are fastest on a CPU).

    Returns:
        :class:`FrozenModel` with ``predict(leg_lengths_mm) -> (position_mm, rotation)``.
    """
    chunk = chunk or model.inference_chunk
    model.eval()
    example = _example_input(model, chunk)
    with torch.no_grad(), warnings.catch_warnings():
        # TorchScript is in maintenance mode upstream; its deprecation warnings are not actionable here.
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(model, example, check_trace=False)
        scripted = torch.jit.optimize_for_inference(torch.jit.freeze(traced))
    return FrozenModel(model, scripted, chunk)
