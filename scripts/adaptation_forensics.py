"""Why an adaptive run's final model stops identifying the arm (issue 23, item 4): the evidence.

Replays the update law of a recorded adaptive LINN episode (``linn``, the E1 linear model) from its
recording: the controller is rebuilt from the run's configuration with the offline weights, and fed
the recorded states and reference step by step (``compute`` then ``adapt``, as the loop does), so
the weights ``Θ_k`` of every step are recovered (checked: the replayed ``p̂`` equals the recorded one,
and the last weights the run's saved final model). Then, along the episode:

* ``Ĥ_k`` at the current state and at every recorded state: its symmetric part's smallest
  eigenvalue, when it first stops being positive definite, its asymmetry;
* which weights drift: ``‖Θ_k − Θ_0‖`` per part (H, C, G, F) and per joint row, against ``‖Θ_0‖``;
* whether the reference excites them: the spectrum of the regressor's Gram matrix
  ``Σ r_k r_kᵀ`` (``r = [φ_H ⊗ ς1, φ_C ⊗ ς2, φ_G, φ_F]``, the vector every row of ``Θ`` moves along)
  over the episode, and of the offline features over the training data;
* the parts of the drift: the same replay with the leak off (``kappa = 0``: the drive alone) and
  with the drive off (the leak alone).

Usage (after ``linn-bench run ARM --method linn --results-dir DIR``)::

    python scripts/adaptation_forensics.py ARM --results-dir DIR [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from linn_bench.core import paths
from linn_bench.experiment.run import build_controller
from linn_bench.experiment.spec import RunSpec
from linn_bench.metrics.episode import headline_bfr, mass_matrix_metrics
from linn_bench.sim.recording import read_episode
from linn_bench.training import checkpoint


def replay(controller, episode, every: int = 1, adapt: bool = True, drive: bool = True):
    """Feed the recorded states to ``controller``; the weights after each ``every``-th step and ``p̂``."""
    js, ref = episode.channels["/joint_state"], episode.channels["/reference"]
    model = controller.model
    thetas, p_hat, regressors = [model.theta.copy()], [], []
    for k in range(len(js["t"])):
        info = controller.compute(js["q"][k], js["qd"][k], ref["q"][k], ref["qd"][k], ref["qdd"][k])
        p_hat.append(np.array(info.p_hat))
        regressors.append(_regressor(model, js["q"][k], js["qd"][k], info))
        if adapt:
            before = model.theta.copy()
            controller.adapt()
            if not drive:  # the leak alone: undo the drive part of this step
                leak = controller.dt * controller.kappa * controller.f * float(np.linalg.norm(info.s))
                model.theta[:] = before * (1.0 - leak)
        if (k + 1) % every == 0:
            thetas.append(model.theta.copy())
    return np.array(thetas), np.array(p_hat), np.array(regressors)


def _regressor(model, q, qd, info) -> np.ndarray:
    """``r = [φ_H ⊗ ς1, φ_C ⊗ ς2, φ_G, φ_F]`` in the column order of ``Θ``'s rows."""
    phi = model.basis(q, qd)
    return np.concatenate([np.outer(phi["H"], info.s1).ravel(), np.outer(phi["C"], info.s2).ravel(), phi["G"],
                           phi["F"]])


def h_stats(model, theta: np.ndarray, q: np.ndarray, qd: np.ndarray) -> dict:
    """``mass_matrix_metrics`` and the asymmetry of ``Ĥ`` with weights ``theta`` at the states."""
    saved = model.theta.copy()
    model.theta[:] = theta
    try:
        out = mass_matrix_metrics(model, q, qd)
        H = np.stack([model.mass_matrix(q[i], qd[i]) for i in range(len(q))])
        out["asymmetry"] = float(np.linalg.norm(H - H.transpose(0, 2, 1)) / np.linalg.norm(H))
        out["H_diag_mean"] = np.mean(np.diagonal(H, axis1=1, axis2=2), axis=0).round(4).tolist()
    finally:
        model.theta[:] = saved
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task")
    parser.add_argument("--method", default="linn")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--results-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    overrides = {k: json.loads(v) if v[:1] in "[{0123456789-.tf" else v for k, v in (s.split("=", 1) for s in args.set)}
    spec = RunSpec.build(args.task, args.method, args.seed, overrides)
    cfg = spec.config_dict()
    run_dir = paths.run_dir(args.results_dir, args.task, args.method, args.seed, cfg, None)
    episode = read_episode(run_dir / "episode.mcap")
    js = episode.channels["/joint_state"]
    q, qd = js["q"], js["qd"]
    T = len(q)
    print(f"{args.task} {args.method} seed {args.seed}: {run_dir}  ({T} steps)")

    controller, model, _ = build_controller(spec, cfg, args.results_dir, progress=False)
    theta0 = model.theta.copy()
    thetas, p_hat, R = replay(controller, episode)
    print(f"replayed p_hat vs recorded: max |diff| = {np.abs(p_hat - episode.channels['/model']['p_hat']).max():.3g} N m")
    final = checkpoint.load(run_dir / "final_model", task=args.task).control_model()
    print(f"replayed final weights vs saved final model: max |diff| = {np.abs(thetas[-1] - final.theta).max():.3g}")

    # 1. Ĥ along the episode
    sub = np.linspace(0, T - 1, 200).astype(int)
    print("\n1. H_hat of the weights of step k: at the current state, and at 200 recorded states")
    print("   k     t(s)  min eig now  not-PD share  min eig all  asymmetry  diag mean at the states")
    first_bad = None
    for k in range(T):
        now = h_stats(model, thetas[k + 1], q[k:k + 1], qd[k:k + 1])
        if first_bad is None and now["H_not_pd_share"] > 0:
            first_bad = k
        if k in (0, 10, 50, 100, 200, 400, 700, 1000, 1500, T - 1):
            every = h_stats(model, thetas[k + 1], q[sub], qd[sub])
            print(f"{k:5d} {k * cfg['control']['period']:7.2f} {now['H_min_eig']:11.4f} {every['H_not_pd_share']:13.3f} "
                  f"{every['H_min_eig']:12.4f} {every['asymmetry']:10.4f}  {every['H_diag_mean']}")
    off = h_stats(model, theta0, q[sub], qd[sub])
    print(f"offline: not-PD share {off['H_not_pd_share']:.3f}, min eig {off['H_min_eig']:.4f}, diag {off['H_diag_mean']}")
    print(f"first step at which H_hat(q_k) is not positive definite: {first_bad}"
          f" (t = {first_bad * cfg['control']['period'] if first_bad is not None else None} s)")

    # 2. which weights drift
    n = model.n_joints
    Theta0 = theta0[: model.Theta.size].reshape(model.Theta.shape)
    ThetaF = thetas[-1][: model.Theta.size].reshape(model.Theta.shape)
    print("\n2. drift ||Theta_final - Theta_0|| by part (and ||Theta_0|| of the part)")
    for part, cols in model.columns.items():
        d = np.linalg.norm(ThetaF[:, cols] - Theta0[:, cols])
        print(f"   {part}: drift {d:9.4f}   offline norm {np.linalg.norm(Theta0[:, cols]):9.4f}   "
              f"per joint row: {np.round(np.linalg.norm(ThetaF[:, cols] - Theta0[:, cols], axis=1), 3).tolist()}")

    # 3. excitation: Gram of the regressor along the episode
    G = R.T @ R / T
    eig = np.linalg.eigvalsh(G)[::-1]
    P = len(eig)
    print(f"\n3. excitation: the regressor r_k has {P} entries; eigenvalues of (1/T) sum r r^T:")
    for tol in (1e-3, 1e-6, 1e-9):
        print(f"   {int(np.sum(eig > tol * eig[0]))} of {P} above {tol:g} of the largest ({eig[0]:.3g})")
    print(f"   effective rank (entropy): {np.exp(-np.sum((p := eig[eig > 0] / eig[eig > 0].sum()) * np.log(p))):.1f}")
    for part, cols in model.columns.items():
        sub_eig = np.linalg.eigvalsh(G[cols, cols])[::-1]
        print(f"   {part} block ({cols.stop - cols.start} entries): {int(np.sum(sub_eig > 1e-6 * sub_eig[0]))} above 1e-6 "
              f"of its largest; largest {sub_eig[0]:.3g}, smallest {sub_eig[-1]:.3g}")

    # where the final H_hat is least positive: the joints of its lowest eigenvector, and what changed
    k_end = T - 1
    saved = model.theta.copy()
    model.theta[:] = thetas[-1]
    H_end = model.mass_matrix(q[k_end], qd[k_end])
    model.theta[:] = theta0
    H_off = model.mass_matrix(q[k_end], qd[k_end])
    model.theta[:] = saved
    w, V = np.linalg.eigh(0.5 * (H_end + H_end.T))
    print(f"   final H_hat at the last state: lowest eigenvalue {w[0]:.4f}, its eigenvector {np.round(V[:, 0], 3).tolist()}")
    dH = H_end - H_off
    print(f"   change of H_hat there: symmetric part's eigenvalues {np.round(np.linalg.eigvalsh(0.5 * (dH + dH.T)), 3).tolist()}, "
          f"antisymmetric part's norm {np.linalg.norm(0.5 * (dH - dH.T)):.3f} (of ||H_off|| = {np.linalg.norm(H_off):.3f})")

    # 4. the parts of the drift: drive alone (kappa = 0), leak alone; how each final model predicts
    print("\n4. decomposition (replays on the recorded states): the final weights and their one-step BFR qd")
    tau = episode.channels["/command"]["tau_applied"]
    dt = cfg["control"]["period"]

    def scores(mdl, theta):
        saved = mdl.theta.copy()
        mdl.theta[:] = theta
        try:
            out = headline_bfr(mdl, q[:-1], qd[:-1], tau[:-1], q[1:], qd[1:], dt, cfg["episode"]["sim_window_s"])
        finally:
            mdl.theta[:] = saved
        return (np.round(out["bfr_qd_onestep_final"], 1).tolist(), np.round(out["bfr_qd_onestep_final_robust"] or [], 1).tolist(),
                out["onestep_final_blowup"])

    print(f"   offline weights: one-step BFR qd {scores(model, theta0)}")
    print(f"   final weights (drive + leak): one-step BFR qd {scores(model, thetas[-1])}")
    for label, change, drive in (("drive alone (kappa = 0)", {"kappa": 0.0}, True), ("leak alone", {}, False)):
        ctrl2, model2, _ = build_controller(spec, cfg, args.results_dir, progress=False)
        for key, value in change.items():
            setattr(ctrl2, key, value)
        th, _, _ = replay(ctrl2, episode, every=T, drive=drive)
        st = h_stats(model2, th[-1], q[sub], qd[sub])
        print(f"   {label}: not-PD share {st['H_not_pd_share']:.3f}, min eig {st['H_min_eig']:.4f}, "
              f"||Theta - Theta_0|| = {np.linalg.norm(th[-1] - theta0):.4f}, one-step BFR qd (plain, robust, blow-up) "
              f"{scores(model2, th[-1])}")
    s = episode.channels["/sliding"]["s"]
    decay = float(np.prod(1 - cfg["control"]["period"] * cfg["control"]["kappa"] * cfg["control"]["f"]
                          * np.linalg.norm(s, axis=1)))
    print(f"   leak factor over the episode: prod(1 - dt kappa f |s_k|) = {decay:.4f}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
