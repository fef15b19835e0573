"""The strong model's recipe, change by change, at one wall-time budget each.

    python -m benchmarks.bench_strong [--minutes 3] [--n-test 20000] [--seed 0]
                                      [--n-total 500000] [--width 192] [--blocks 3]

Every variant trains ``resmlp`` (0.45M parameters, 9D head) with the ``laptop`` preset (500k poses,
batch 1024, one-cycle to 2e-3, clipping at 1, standardisation) for as many epochs as fit in
``--minutes`` on this machine: a short calibration run of the same variant times an epoch first,
because the variants' steps cost different times. Evaluated on ``--n-test`` fresh Table 1
poses (seed 2024). The variants, each one change from the one before:

* ``adamw``: AdamW, the SVD of eq. (16) in the loss (the recipe of the first shipped ``resmlp``);
* ``+raw-loss``: ``rotation_loss="raw"``, the SVD only at prediction (no SVD backward per step);
* ``+muon``: Muon on the hidden matrices (:class:`gspfk.learning.optim.MuonWithAdamW`);
* ``+rotation-weight-3``: the rotation term of the loss weighted 3x (the shipped recipe).

Then three alternatives to the last, each one change from ``+rotation-weight-3``, that buy more
poses a second: on a 2-core CPU Muon's Newton-Schulz iterations on the six hidden matrices cost
about what a 1024-pose forward and backward pass costs, once a step whatever the batch:

* ``+batch-2048``: batch 2048, the peak rate scaled by sqrt(2) (2.8e-3);
* ``+batch-4096``: batch 4096, peak rate 4e-3;
* ``+width-128x4``: 128 wide, 4 blocks (0.27M parameters, about half the cost of a pose).

Writes ``benchmarks/results/strong.json``. A short budget says which change helps at that budget;
``python -m tools.make_pretrained resmlp`` is the full 15-minute run.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile

from gspfk.learning.train import TrainConfig, train
from gspfk.paper import TEST_SEED, table3_row

from ._common import add_output_argument, emit, machine

_SHIPPED = dict(optimizer="muon", model_kwargs={"rotation_loss": "raw", "rotation_weight": 3.0})
VARIANTS = {
    "adamw": dict(optimizer="adamw", model_kwargs={}),
    "+raw-loss": dict(optimizer="adamw", model_kwargs={"rotation_loss": "raw"}),
    "+muon": dict(optimizer="muon", model_kwargs={"rotation_loss": "raw"}),
    "+rotation-weight-3": _SHIPPED,
    "+batch-2048": {**_SHIPPED, "batch_size": 2048, "lr": 2.8e-3},
    "+batch-4096": {**_SHIPPED, "batch_size": 4096, "lr": 4e-3},
    "+width-128x4": {**_SHIPPED, "model_kwargs": {**_SHIPPED["model_kwargs"], "width": 128, "blocks": 4}},
}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=3.0, help="training budget of each variant")
    ap.add_argument("--n-test", type=int, default=20_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-total", type=int, default=500_000, help="poses generated (80% train)")
    ap.add_argument("--width", type=int, default=192)
    ap.add_argument("--blocks", type=int, default=3)
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS), help="a subset to run")
    add_output_argument(ap, "strong")
    a = ap.parse_args(argv)
    if not a.minutes > 0:
        ap.error("--minutes must be positive")
    runs = {}
    with tempfile.TemporaryDirectory() as cache:  # (the 500k poses are made once, then cached)
        for name in a.variants:
            parts = VARIANTS[name]
            size = {"width": a.width, "blocks": a.blocks}
            base = TrainConfig.preset(
                "laptop", model="resmlp", seed=a.seed, n_eval=0, n_total=a.n_total, optimizer=parts["optimizer"],
                model_kwargs={**size, **parts["model_kwargs"]}, batch_size=parts.get("batch_size"), lr=parts.get("lr"),
            )  # fmt: skip
            # two epochs, the second timed: a first epoch pays one-off costs (the first variant's
            # took 12 s where its later epochs took 7.5, and got 1.9 of its 3 minutes)
            calib = train(dataclasses.replace(base, epochs=2), None, progress=False, cache_dir=cache)
            epoch_s = calib.history[-1]["epoch_s"]
            epochs = max(1, int(a.minutes * 60 / epoch_s))
            result = train(dataclasses.replace(base, epochs=epochs), None, progress=False, cache_dir=cache)
            runs[name] = {
                "parts": parts,
                "epochs": epochs,
                "calibration_epoch_s": epoch_s,
                "train_wall_s": sum(r["epoch_s"] for r in result.history),
                "metrics": table3_row(result.model, n=a.n_test, seed=TEST_SEED),
            }
    res = {
        "benchmark": "strong", "minutes": a.minutes, "seed": a.seed, "n_total": a.n_total,
        "model_kwargs": {"width": a.width, "blocks": a.blocks}, "machine": machine(), "runs": runs,
    }  # fmt: skip
    rows = [
        [n, r["epochs"], f"{r['train_wall_s'] / 60:.1f}", f"{r['metrics']['trans_median_mm']:.4f}",
         f"{r['metrics']['trans_acc_0.5mm']:.2f}", f"{r['metrics']['rot_median_deg']:.4f}",
         f"{r['metrics']['rot_acc_0.5deg']:.2f}"]
        for n, r in runs.items()
    ]  # fmt: skip
    emit(res, rows, ["variant", "epochs", "train min", "trans Md mm", "< 0.5 mm %", "rot Md deg", "< 0.5 deg %"],
         a.out_json)  # fmt: skip


if __name__ == "__main__":
    main()
