"""Run by ``torchrun`` in tests/test_train.py: one tiny training run, each rank saving its parameters."""

import sys
from pathlib import Path

import torch

from gspfk.learning.train import TrainConfig, train

out = Path(sys.argv[1])
cache = Path(sys.argv[2])
cfg = TrainConfig(
    model="resmlp", model_kwargs={"width": 16, "blocks": 1}, epochs=2, batch_size=64, n_total=640, n_eval=64,
    optimizer="adamw", schedule="onecycle", grad_clip=1.0, standardize=True, device="cpu",
)  # fmt: skip
res = train(cfg, out / "run", progress=False, cache_dir=cache)
rank = torch.distributed.get_rank()
torch.save({k: v.detach().clone() for k, v in res.model.state_dict().items()}, out / f"rank{rank}.pt")
torch.save(res.history, out / f"history{rank}.pt")
torch.distributed.destroy_process_group()
