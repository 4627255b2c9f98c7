"""Monte Carlo error analysis of the calibration (thesis section 3.1, Figures 3.1-3.5, Tables 3.1-3.4).

As in the thesis ("Error analysis", eqs. 3.1-3.2): a known rig is reprojected into "virtual
images" of the target in n = 8 robot poses, white pixel noise of standard deviation sigma is
added, the calibration runs T times per noise level, and the mean absolute errors are plotted
against sigma, before (dashed: steps 1-2) and after (solid: step 3) the final optimization.
The Cramer-Rao bound of the same geometry is added (dotted) for reference.

Figure mapping: 3.1 / 3.2 intrinsics of camera 1 / 2 (alpha, beta, gamma, u0, v0, pixels);
3.3 ``X_C1C2`` (thesis ``T_c2^c1``), 3.4 ``X_BC1`` (the thesis's ``T_b^c1 = X_C1B`` inverted; the
errors of the reported pose), 3.5 ``X_GT`` (thesis ``T_g^t = X_TG``): translation components (mm)
and roll-pitch-yaw angles (deg). The subset comparison of Tables 3.1-3.4 calibrates with all
views, the odd views (1, 3, 5, 7) and the even views (2, 4, 6, 8).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..camera import K_parameters
from ..geometry import invert_pose, rpy_deg_from_rotation
from .bundle import cramer_rao_bound
from .observations import CalibrationError, CalibrationObservations
from .pipeline import calibrate, compare_with_truth, make_synthetic_dataset

__all__ = ["run_monte_carlo", "plot_monte_carlo", "subset_comparison", "write_monte_carlo_outputs", "OUTLIER_CASE",
           "outlier_observations", "std_check"]

_INTRINSICS = ("alpha", "beta", "gamma", "u0", "v0")


def _component_errors(estimate, truth):
    """Absolute component errors: intrinsics (px) per camera, poses (mm, deg) per name."""
    errors = {}
    for k in range(estimate.num_cameras):
        values = np.array(K_parameters(estimate.K[k]))
        true_values = np.array(K_parameters(truth.K[k]))
        order = [0, 1, 2, 3, 4]  # K_parameters gives alpha, beta, gamma, u0, v0
        for name, index in zip(_INTRINSICS, order):
            errors[f"cam{k + 1}_{name}_px"] = float(abs(values[index] - true_values[index]))
    true_poses = truth.named_poses()
    for name, X in estimate.named_poses().items():
        X_true = true_poses[name]
        dt = 1000.0 * np.abs(X[:3, 3] - X_true[:3, 3])
        drpy = rpy_deg_from_rotation(X[:3, :3]) - rpy_deg_from_rotation(X_true[:3, :3])
        drpy = np.abs((drpy + 180.0) % 360.0 - 180.0)
        for axis, value in zip("xyz", dt):
            errors[f"{name}_t{axis}_mm"] = float(value)
        for axis, value in zip("xyz", drpy):
            errors[f"{name}_theta_{axis}_deg"] = float(value)
    return errors


def run_monte_carlo(sigmas=(0.05, 0.1, 0.2, 0.5, 1.0), trials=10, num_poses=8, seed=0, skew=True,
                    setup="eye-to-hand", num_cameras=2, progress=None, with_crb=True):
    """Errors against pixel noise sigma, mean over ``trials`` noise draws per sigma.

    Parameters
    ----------
    sigmas : sequence of float
        Pixel noise levels (per coordinate).
    trials : int
        Noise draws per level (the thesis used 10).
    progress : callable, optional
        Called with a one-line message after each noise level.

    Returns
    -------
    dict
        ``sigmas``, ``trials``, ``before`` / ``after``: {component key: [mean abs error per sigma]},
        ``metrics``: {issue-3 metric key (after, plus ``before_``): [mean per sigma]},
        ``crb``: {metric key: [CRB-predicted mean abs error per sigma]}, ``failures`` per sigma,
        ``wall_seconds``.
    """
    if trials < 1:
        raise CalibrationError(f"trials: must be >= 1, got {trials}")
    sigmas = [float(s) for s in sigmas]
    if not sigmas or min(sigmas) < 0:
        raise CalibrationError(f"sigmas: need non-negative noise levels, got {sigmas}")
    start = time.perf_counter()
    before, after, metrics, crb, failures = {}, {}, {}, {}, []
    crb_unit = None
    for n_sigma, sigma in enumerate(sigmas):
        sums_before, sums_after, sums_metrics, count, failed = {}, {}, {}, 0, 0
        for trial in range(trials):
            observations, truth, _ = make_synthetic_dataset(
                num_poses=num_poses, sigma_px=sigma, seed=seed + 1000 * n_sigma + trial, setup=setup,
                num_cameras=num_cameras)
            try:
                result = calibrate(observations, skew=skew)
            except CalibrationError:
                failed += 1
                continue
            count += 1
            for store, estimate in ((sums_before, result.initial), (sums_after, result.final)):
                for key, value in _component_errors(estimate, truth).items():
                    store[key] = store.get(key, 0.0) + value
            for key, value in compare_with_truth(result, truth).items():
                sums_metrics[key] = sums_metrics.get(key, 0.0) + value
            if with_crb and crb_unit is None:
                crb_unit = cramer_rao_bound(observations, truth, 1.0, skew=skew, samples=50000).mean_abs_errors
        for store, sums in ((before, sums_before), (after, sums_after), (metrics, sums_metrics)):
            for key, value in sums.items():
                store.setdefault(key, [np.nan] * len(sigmas))[n_sigma] = value / max(count, 1)
        failures.append(failed)
        if progress:
            summary = metrics.get("X_BC1_translation_error_mm", [np.nan] * len(sigmas))[n_sigma]
            progress(f"sigma {sigma:g} px: {count}/{trials} trials, mean X_BC1 translation error "
                     f"{summary:.2f} mm ({time.perf_counter() - start:.1f} s)")
    if crb_unit is not None:
        crb = {key: [value * s for s in sigmas] for key, value in crb_unit.items()}
    return {"sigmas": sigmas, "trials": int(trials), "num_poses": int(num_poses), "setup": setup,
            "before": before, "after": after, "metrics": metrics, "crb": crb, "failures": failures,
            "wall_seconds": time.perf_counter() - start}


def plot_monte_carlo(results, out_dir):
    """Figures 3.1-3.5 as PNGs (matplotlib Figures, no pyplot: no backend is set). Returns the list of paths."""
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sigmas = results["sigmas"]
    before, after, crb = results["before"], results["after"], results.get("crb", {})
    paths = []
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
    cameras = sorted({key.split("_")[0] for key in after if key.startswith("cam")})
    for figure_number, cam in enumerate(cameras, start=1):
        fig = Figure(figsize=(16, 3.4))
        axes = fig.subplots(1, 5)
        for ax, name, color in zip(axes, _INTRINSICS, colors):
            key = f"{cam}_{name}_px"
            ax.plot(sigmas, before.get(key, []), "--", color=color, label="before")
            ax.plot(sigmas, after.get(key, []), "-", color=color, label="after")
            ax.set_title(f"{name} error (px)")
            ax.set_xlabel("sigma (px)")
            ax.grid(True, alpha=0.3)
        axes[0].legend()
        fig.suptitle(f"Figure 3.{figure_number}: intrinsic errors, camera {cam[3:]} "
                     f"(dashed before, solid after the final optimization; mean of {results['trials']} trials)")
        fig.tight_layout()
        path = out_dir / f"fig3_{figure_number}_intrinsics_{cam}.png"
        fig.savefig(path, dpi=100)
        paths.append(path)
    pose_names = [name for name in ("X_C1C2", "X_BC1", "X_GT", "X_GC1", "X_BT")
                  if f"{name}_tx_mm" in after]
    numbers = {"X_C1C2": 3, "X_BC1": 4, "X_GC1": 4, "X_GT": 5, "X_BT": 5}
    for name in pose_names:
        fig = Figure(figsize=(11, 3.8))
        axes = fig.subplots(1, 2)
        for axis, color in zip("xyz", colors):
            axes[0].plot(sigmas, before[f"{name}_t{axis}_mm"], "--", color=color)
            axes[0].plot(sigmas, after[f"{name}_t{axis}_mm"], "-", color=color, label=f"t_{axis}")
            axes[1].plot(sigmas, before[f"{name}_theta_{axis}_deg"], "--", color=color)
            axes[1].plot(sigmas, after[f"{name}_theta_{axis}_deg"], "-", color=color, label=f"theta_{axis}")
        for key, ax in ((f"{name}_translation_error_mm", axes[0]), (f"{name}_rotation_error_deg", axes[1])):
            if key in crb:
                ax.plot(sigmas, crb[key], ":", color="black", label="CRB (norm)")
        axes[0].set_ylabel("|translation error| (mm)")
        axes[1].set_ylabel("|Euler angle error| (deg)")
        for ax in axes:
            ax.set_xlabel("sigma (px)")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle(f"Figure 3.{numbers[name]}: errors in {name} (dashed before, solid after)")
        fig.tight_layout()
        path = out_dir / f"fig3_{numbers[name]}_{name}.png"
        fig.savefig(path, dpi=100)
        paths.append(path)
    return paths


def subset_comparison(observations, skew=True, distortion="none"):
    """Tables 3.1-3.4: calibrate with all views, odd views (1, 3, 5, ...) and even views (2, 4, ...).

    Returns
    -------
    dict
        {subset label: {"views": [...], "cam{k}": {alpha, beta, gamma, u0, v0}, "T_b^c1" / "T_c2^c1":
        {t_m: [...], rpy_deg: [...]}, "rms_px"}}; ``T_b^c1`` is ``X_C1B`` (thesis Table 3.3),
        ``T_c2^c1`` is ``X_C1C2`` (Table 3.4). A subset that fails gets an ``error`` entry.
    """
    n = observations.num_views
    subsets = {f"images 1-{n}": list(range(n)), "odd images": list(range(0, n, 2)),
               "even images": list(range(1, n, 2))}
    table = {}
    for label, views in subsets.items():
        entry = {"views": [v + 1 for v in views]}
        try:
            result = calibrate(observations.subset(views), skew=skew, distortion=distortion)
        except CalibrationError as error:
            entry["error"] = str(error)
            table[label] = entry
            continue
        for k, K in enumerate(result.final.K):
            entry[f"cam{k + 1}"] = dict(zip(_INTRINSICS, (float(v) for v in K_parameters(K))))
        if result.final.X_RC1 is not None and result.setup == "eye-to-hand":
            X_C1B = invert_pose(result.final.X_RC1)
            entry["T_b^c1"] = {"t_m": X_C1B[:3, 3].tolist(), "rpy_deg": rpy_deg_from_rotation(X_C1B[:3, :3]).tolist()}
        if result.final.num_cameras > 1:
            X = result.final.X_C1C2
            entry["T_c2^c1"] = {"t_m": X[:3, 3].tolist(), "rpy_deg": rpy_deg_from_rotation(X[:3, :3]).tolist()}
        entry["rms_px"] = result.rms_px
        table[label] = entry
    return table


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_monte_carlo_outputs(results, out_dir, subsets=None):
    """Write ``montecarlo.json`` (+ ``subsets`` if given) and the PNG figures into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = plot_monte_carlo(results, out_dir)
    document = dict(results)
    if subsets is not None:
        document["subset_comparison"] = subsets
    document["figures"] = [p.name for p in paths]
    json_path = out_dir / "montecarlo.json"
    json_path.write_text(json.dumps(_jsonable(document), indent=2))
    return [json_path] + paths


# ------------------------------------------------------------------------------ reported std vs spread
#: The outlier case of the tests: 6 of the 48 corners of camera 1's second view moved 15-25 px
#: in u and v on thesis-like stereo data with 0.1 px noise, solved with the Cauchy loss at 0.5 px.
OUTLIER_CASE = {"num_poses": 8, "sigma_px": 0.1, "camera": 0, "view": 1, "num_outliers": 6,
                "outlier_px": (15.0, 25.0), "f_scale_px": 0.5}

#: Parameter classes of :func:`std_check`, by the end of the parameter's name.
STD_CHECK_CLASSES = ("intrinsics", "rotation", "translation")


def outlier_observations(seed, outliers=True):
    """The outlier case (:data:`OUTLIER_CASE`) for one seed: (observations, truth).

    The seed draws the pixel noise (:func:`~vfdrake.calibration.pipeline.make_synthetic_dataset`)
    and, from its own generator, which corners are outliers and by how much.
    """
    case = OUTLIER_CASE
    observations, truth, _ = make_synthetic_dataset(case["num_poses"], case["sigma_px"], seed=seed)
    if not outliers:
        return observations, truth
    rng = np.random.default_rng(seed)
    image_points = observations.image_points.copy()
    bad = rng.choice(observations.num_corners, case["num_outliers"], replace=False)
    image_points[case["camera"], case["view"], bad] += rng.uniform(*case["outlier_px"], (case["num_outliers"], 2))
    corrupted = CalibrationObservations(observations.object_points, image_points, observations.image_size,
                                        observations.X_BG)
    return corrupted, truth


def _parameter_class(name):
    if name.startswith("cam"):
        return "intrinsics"
    return "rotation" if name[-2:] in ("rx", "ry", "rz") else "translation"


def std_check(draws=100, cases=(("cauchy", True), ("linear", False), ("linear", True)), seed=1000, progress=None):
    """Reported standard deviations against the Monte Carlo spread on the outlier case.

    For each (loss, with outliers) case, ``draws`` seeded re-draws of the noise and the outliers
    (:func:`outlier_observations`, seeds ``seed, seed + 1, ...``) are solved by
    :func:`~vfdrake.calibration.bundle.bundle_adjust` from the truth; the spread of a parameter
    is the standard deviation of its estimates, its reported std the RMS over the draws of the
    std the solution reports. A ratio reported / spread of 1 is honest; its sampling error is
    about ``1 / sqrt(2 draws)``.

    Parameters
    ----------
    draws : int
        Re-draws per case (at least 3).
    cases : sequence of (str, bool)
        Loss and whether the outliers are added.
    seed : int
        Seed of the first draw.
    progress : callable(str), optional
        One line per case.

    Returns
    -------
    dict
        ``parameter_names``, ``draws``, ``case`` (:data:`OUTLIER_CASE`) and ``cases``: for each
        ``"<loss>"`` / ``"<loss>_clean"`` case: ``ratio`` {parameter: reported / spread},
        ``class_ratio`` {intrinsics, rotation, translation: median of the class}, ``min_ratio``,
        ``max_ratio``, ``reported_std``, ``spread`` (pixels, rad, m), ``seconds``.
    """
    from .bundle import bundle_adjust

    if int(draws) < 3:
        raise CalibrationError(f"draws: need at least 3 re-draws for a spread, got {draws}")
    document = {"draws": int(draws), "seed": int(seed), "case": dict(OUTLIER_CASE), "cases": {}}
    for loss, with_outliers in cases:
        start = time.perf_counter()
        errors, variances = [], []
        for draw in range(int(draws)):
            observations, truth = outlier_observations(seed + draw, outliers=with_outliers)
            result = bundle_adjust(observations, truth, loss=loss, f_scale_px=OUTLIER_CASE["f_scale_px"])
            errors.append(result.x - result.problem.pack(truth))
            variances.append(np.diag(result.covariance))
        names = list(result.problem.parameter_names)
        spread = np.std(errors, axis=0, ddof=1)
        reported = np.sqrt(np.mean(variances, axis=0))
        ratio = reported / spread
        classes = {c: float(np.median([r for n, r in zip(names, ratio) if _parameter_class(n) == c]))
                   for c in STD_CHECK_CLASSES}
        key = loss if with_outliers else f"{loss}_clean"
        document["parameter_names"] = names
        document["cases"][key] = {
            "loss": loss, "outliers": bool(with_outliers), "ratio": dict(zip(names, ratio.tolist())),
            "class_ratio": classes, "min_ratio": float(ratio.min()), "max_ratio": float(ratio.max()),
            "reported_std": dict(zip(names, reported.tolist())), "spread": dict(zip(names, spread.tolist())),
            "seconds": time.perf_counter() - start}
        if progress:
            progress(f"std check, {loss} loss {'with' if with_outliers else 'without'} outliers, {draws} draws: "
                     f"reported std / Monte Carlo spread {ratio.min():.2f}-{ratio.max():.2f} over the "
                     f"{len(names)} parameters; median " + ", ".join(f"{c} {v:.2f}" for c, v in classes.items())
                     + f" ({time.perf_counter() - start:.1f} s)")
    return document
