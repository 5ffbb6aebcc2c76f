"""The demo on the toy reach world: the whole learning half of VideoDex, end to end.

plentiful "human" clips (a shifted domain) -> pretrain (action prior) -> few robot demos ->
fine-tune, against BC-NDP trained on the robot demos only; both scored on the same seeded
episodes with train and held-out test objects. Every stage is cached in `out/`: a second run
reuses the datasets, features and checkpoints that exist.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from videodex.data import toy
from videodex.data.trajectory import Embodiment, Source
from videodex.policy.config import METHODS, Method, PolicyConfig, TrainConfig
from videodex.policy.plots import plot_trajectory
from videodex.policy.predictor import PolicyPredictor
from videodex.policy.train import train


@dataclasses.dataclass(frozen=True)
class ToyDemoConfig:
    n_human: int = 400
    n_robot: int = 16
    pretrain_steps: int = 800
    finetune_steps: int = 300
    eval_episodes: int = 100
    encoder: str = "tiny"
    freeze_encoder: bool = False
    seed: int = 0

    @classmethod
    def quick(cls) -> ToyDemoConfig:
        return cls(n_human=64, n_robot=12, pretrain_steps=30, finetune_steps=20, eval_episodes=20)


def run_toy_demo(
    out: str | Path,
    *,
    quick: bool = False,
    cfg: ToyDemoConfig | None = None,
    methods: tuple[Method, ...] = (Method.VIDEODEX, Method.BC_NDP),
) -> dict:
    cfg = cfg or (ToyDemoConfig.quick() if quick else ToyDemoConfig())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "demo_config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=2) + "\n")
    t0 = time.perf_counter()
    human = out / "data" / "human"
    robot = out / "data" / "robot"
    toy.generate(str(human), cfg.n_human, source=Source.HUMAN, seed=cfg.seed, progress=True)
    toy.generate(str(robot), cfg.n_robot, source=Source.ROBOT, seed=cfg.seed, progress=True)
    results: dict[str, dict] = {}
    for m in methods:
        spec = METHODS[m]
        pcfg = PolicyConfig(
            architecture=spec.architecture, hand_dim=Embodiment.LEAP.hand_dim, encoder=cfg.encoder
        )
        tcfg = TrainConfig(
            method=m,
            pretrain_steps=cfg.pretrain_steps,
            finetune_steps=cfg.finetune_steps,
            seed=cfg.seed,
            freeze_encoder=cfg.freeze_encoder,
            device="auto",
            log_every=10 if quick else 50,
        )
        run_dir = out / "runs" / m.value
        ckpt = run_dir / "policy.pt"
        if not ckpt.exists():
            train(tcfg, pcfg, run_dir, pretrain=human if spec.pretrain else None, finetune=robot)
        pred = PolicyPredictor.load(ckpt)
        results[m.value] = {
            split: toy.evaluate(pred, split=split, n=cfg.eval_episodes).to_dict()
            for split in ("train", "test")
        }
        ep, _ = toy.make_episode(
            toy.first_eval_seed("test"),
            source=Source.ROBOT,
            split="test",
            embodiment=Embodiment.LEAP,
        )
        plot_trajectory(
            pred.predict(ep.image, ep.initial_state),
            out / f"traj_{m.value}.png",
            title=f"{m.value} on a test episode (dashed: expert)",
            reference=ep.actions,
        )
    table = format_table(results)
    plot_success(results, out / "success.png")
    print(table)
    elapsed = time.perf_counter() - t0
    report = [
        "# VideoDex demo: toy reach world",
        "",
        f"{cfg.n_human} human clips (pretraining), {cfg.n_robot} robot demos (fine-tuning); "
        f"{cfg.eval_episodes} paired evaluation episodes per split. "
        f"Success = final wrist within 3 cm of the disc, low, and the right grasp.",
        "",
        table,
        "",
        "![success rates](success.png)",
        "",
        *[f"![{m}](traj_{m}.png)" for m in results],
        "",
        "Training curves: " + ", ".join(f"[{m}](runs/{m}/report.md)" for m in results),
        "",
        f"Wall time {elapsed:.0f} s.",
        "",
    ]
    (out / "report.md").write_text("\n".join(report))
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    return results


def format_table(results: dict[str, dict]) -> str:
    lines = [
        "| method | split | success | 95 % CI | mean L1 | final xy error (cm) |",
        "|---|---|---|---|---|---|",
    ]
    for m, by_split in results.items():
        for split, r in by_split.items():
            lo, hi = r["ci95"]
            lines.append(
                f"| {m} | {split} | {r['success_rate']:.2f} ({r['successes']}/{r['n']}) "
                f"| [{lo:.2f}, {hi:.2f}] | {r['mean_l1']:.4f} | "
                f"{100 * r['final_xy_error_m']:.1f} |"
            )
    return "\n".join(lines)


def plot_success(results: dict[str, dict], path: Path) -> None:
    """Bar chart of success rates with their Wilson 95 % intervals, per method and split."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    methods = list(results)
    fig, ax = plt.subplots(figsize=(5, 3))
    for k, split in enumerate(("train", "test")):
        rates = np.array([results[m][split]["success_rate"] for m in methods])
        ci = np.array([results[m][split]["ci95"] for m in methods])
        x = np.arange(len(methods)) + 0.38 * (k - 0.5)
        ax.bar(
            x,
            rates,
            width=0.36,
            label=f"{split} objects",
            yerr=[rates - ci[:, 0], ci[:, 1] - rates],
            capsize=3,
        )
    ax.set_xticks(np.arange(len(methods)), methods)
    ax.set_ylim(0, 1)
    ax.set_ylabel("success rate")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
