"""The examples each sub-command's ``--help`` ends with (its epilog), one to three per command,
kept apart from the argument tree (:mod:`jadsumo.cli.parser`) so that both stay short."""

from __future__ import annotations

__all__ = ["EXAMPLES", "epilog"]

EXAMPLES: dict[str, list[tuple[str, str]]] = {
    "run": [
        ("jadsumo run", "the default preset into runs/default/"),
        ("jadsumo run paper-proper-da --out runs/pda", "a paper case, JAD with DA"),
        ("jadsumo run my.toml --set driver.T_s=1.3 --set seed=2", "a file with two overrides"),
    ],
    "plot": [
        ("jadsumo plot runs/default", "time_space.png, loop_speeds.png, ... into the run"),
    ],
    "estimate": [
        ("jadsumo estimate runs/default", "the EKF again on the run's loop data"),
        (
            "jadsumo estimate runs/default --method open-loop --set ctm.v_fr_mps=30",
            "the open loop from other initial parameters",
        ),
    ],
    "plan-error": [
        ("jadsumo plan-error runs/pda", "a JAD run (with its own twin/): each source's share"),
        ("jadsumo plan-error runs/paper/paper-proper-da-s10*", "the paper's runs over seeds"),
    ],
    "paper": [
        ("jadsumo paper --full --dry-run", "list the whole set's runs, write nothing"),
        (
            "jadsumo paper --jobs 2",
            "the named cases at seeds 101-110 into runs/paper/ (71 runs: ~10 min on 2 cores)",
        ),
        (
            "jadsumo paper --full --jobs 2",
            "the whole set: also the oracle, the option variants, the sensitivity grid and the "
            "robustness set (312 runs at the paper step: ~70 min on 2 idle cores)",
        ),
    ],
    "sweep": [
        ("jadsumo sweep grid.toml --dry-run", "list the grid's runs, write nothing"),
        ("jadsumo sweep grid.toml --jobs 2 --out runs/grid", "run (or resume) the grid"),
        ("jadsumo sweep grid.toml --backend ray --address auto", "on a Ray cluster"),
    ],
    "replay": [
        ("jadsumo replay runs/pda --from 1800", "watch in sumo-gui from 30 min on"),
        (
            "xvfb-run -a jadsumo replay runs/pda --until 1200 --screenshot view.png",
            "headless: one PNG of the view",
        ),
    ],
    "net": [
        ("jadsumo net", "regenerate sumo_net/ from the default scenario"),
        ("jadsumo net --scenario my.toml --out /tmp/net", "the network of another road"),
    ],
    "estimators": [
        ("jadsumo estimators --seeds 101-103 --out runs/estimators", "EKF, EnKF, open loop"),
        (
            "jadsumo estimators --methods ekf,enkf --initial ue --set estimation.ensemble_size=100",
            "larger ensembles, from the UE parameters",
        ),
    ],
    "bench": [
        ("jadsumo bench --steps 0.1 --duration 600 --repeat 1 --sweep 0", "a quick look"),
        ("jadsumo bench --json > bench.json", "the full report as JSON"),
    ],
    "presets": [
        ("jadsumo presets", "the packaged presets and what each is"),
    ],
    "show": [
        ("jadsumo show paper-ue-da", "a preset, resolved (its base included) and validated"),
        ("jadsumo show my.toml --set driver.T_s=1.3", "a file with an override"),
        ("jadsumo show default > my.toml", "a complete scenario file to edit"),
    ],
}


def epilog(command: str) -> str:
    """The ``examples:`` block of a sub-command's help (for RawDescriptionHelpFormatter)."""
    return "examples:\n" + "\n".join(f"  # {what}\n  {cmd}" for cmd, what in EXAMPLES[command])
