"""The paper's reported §V numbers (STL-10, its own GD placement and channel), for printing beside
ours. Accuracies in %; each entry names where in the paper it is stated.

Fig. 3 and Fig. 4 are plots whose values the text gives only as differences; Table III–V are
tables. These are the paper's numbers, not targets: docs/results/section_v.md says which claims
reproduce here and why the others do not.
"""

from __future__ import annotations

from typing import Any

FIG3_GAPS: dict[str, Any] = {
    "source": "§V-C text on Fig. 3 (K = 4, U = 2)",
    "hdrl_moe_minus_gi": {600: 2.63, 800: 4.32},
    "hdrl_moe_minus_hdrl_max": 1.28,
    "hdrl_moe_minus_hdrl_ue": {600: 0.60, 1000: 2.30},
    "all_similar_at_or_below_m": 400,
    "ft": "nearly invariant in d_max and below HDRL-MoE",
}

TABLE_IV: dict[str, Any] = {
    "source": "Table IV: successful offloading ratio (%) per GD, d_max = 0.8 km, U = 2, 200 test episodes",
    "rows": {  # GD 1..4, averaged
        "hdrl_moe": [98.79, 99.12, 98.67, 97.75, 98.58],
        "hdrl_ue": [98.72, 98.93, 98.41, 97.49, 98.39],
        "ft": [98.98, 99.32, 98.45, 97.96, 98.63],
        "hdrl": [98.69, 98.10, 97.99, 96.75, 97.88],
        "gi": [94.44, 97.08, 95.13, 95.83, 95.62],
    },
    # §V-C: "lower average successful offloading ratios of 97.88 % and 95.62 %, resulting in
    # performance degradations of 0.70 % and 2.96 % compared to HDRL-MoE" — the success-ratio gaps
    "success_gap_vs_hdrl_moe": {"hdrl": 0.70, "gi": 2.96},
}

FIG4_GAPS: dict[str, Any] = {
    "source": "§V-D text on Fig. 4 (non-IID, d_max = 0.8 km, U = 2)",
    "accuracy_gap_vs_hdrl_moe": {"hdrl": -1.07, "hdrl_ue": -3.56},
    "hdrl_moe_flies_toward": "GD 1 and GD 2 (the hardest data)",
    "gi_favours": "GD 3 and GD 4 (the easiest data)",
}

TABLE_V: dict[str, Any] = {
    "source": "Table V: accuracy (%) vs K, d_max = 0.8 km, U = K/2",
    "hdrl_moe": {2: 82.03, 4: 81.55, 8: 80.60, 16: 79.23},
    "hdrl": {2: 81.88, 4: 80.13, 8: 77.19, 16: 74.53},
    "gain": {2: 0.15, 4: 1.42, 8: 3.41, 16: 4.70},
}

FIG5: dict[str, Any] = {
    "source": "§V-E text on Fig. 5 (d_max = 0.8 km, U = K/2)",
    "episodes_to_highest_reward": {"hdrl_moe": 2500, "hdrl": 3500},
    "at_k": [8, 16],
}

TABLE_III: dict[str, Any] = {
    "source": "Table III: HDRL-MoE accuracy (%), K = 4, U = 2, d_max = 0.8 km, one hyper-parameter changed",
    "default": 83.62,
    "rows": {
        "train.tau_xi0": {0.3: 78.12, 1.0: 82.26, 3.0: 76.55},
        "train.tau_omega0": {0.3: 78.88, 1.0: 82.71, 3.0: 77.33},
        "train.lr_actor": {1e-5: 79.02, 5e-4: 81.95, 1e-3: 80.23},
        "train.lr_critic": {1e-4: 79.91, 5e-4: 82.41, 1e-2: 81.64},
        "train.heading_noise_var0": {0.01: 80.31, 0.05: 82.88, 0.5: 82.22},
        "train.decay": {0.95: 81.75, 0.99: 83.42, 0.999: 82.96},
    },
}


def paper_values(experiment: str) -> dict[str, Any]:
    """The paper's numbers for an experiment file's name (`paper_fig3`, `tradeoff_table5`, ...)."""
    kind = experiment.split("_", 1)[-1]
    return {
        "fig3": {"fig3": FIG3_GAPS, "table4": TABLE_IV},
        "main": {"fig3": FIG3_GAPS, "table4": TABLE_IV},
        "noniid": {"fig4": FIG4_GAPS},
        "table5": {"table5": TABLE_V, "fig5": FIG5},
        "table5_large": {"table5": TABLE_V},
        "table3": {"table3": TABLE_III},
    }.get(kind, {})
