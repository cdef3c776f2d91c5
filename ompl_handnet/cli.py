"""The ``ompl-handnet`` command line."""
from __future__ import annotations

import argparse
import math
import sys

from . import __version__
from .benchmark.config import SPLITS
from .executor import BACKENDS


class _Parser(argparse.ArgumentParser):
    """Bad arguments: one line ``ompl-handnet: error: ...`` and exit status 2 (no usage dump)."""

    def error(self, message):
        sub = self.prog.removeprefix("ompl-handnet").strip()
        self.exit(2, f"ompl-handnet: error: {sub + ': ' if sub else ''}{message} (see {self.prog} --help)\n")


def _int_at_least(minimum: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return v

    parse.__name__ = f"integer >= {minimum}"
    return parse


def _finite(minimum: float | None = None, strict: bool = False, maximum: float | None = None):
    """A finite float (>= minimum, or > minimum if strict; <= maximum)."""
    bound = "" if minimum is None else f" {'>' if strict else '>='} {minimum:g}"
    bound += "" if maximum is None else f"{' and' if bound else ''} <= {maximum:g}"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if (not math.isfinite(v) or (minimum is not None and (v < minimum or (strict and v <= minimum)))
                or (maximum is not None and v > maximum)):
            raise argparse.ArgumentTypeError(f"must be a finite number{bound}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


def _folder(text: str) -> str:
    """An output folder: it may not exist yet, but must not be a file."""
    from pathlib import Path

    p = Path(text)
    if not text or (p.exists() and not p.is_dir()):
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder")
    for q in p.absolute().parents:
        if q.exists():
            if not q.is_dir():
                raise argparse.ArgumentTypeError(f"{text!r}: {q} is not a folder")
            break
    return text


def _out_file(text: str) -> str:
    """An output file: its folder must exist and it must not be a folder."""
    from pathlib import Path

    p = Path(text)
    if not text or p.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file name")
    if not p.absolute().parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: folder {p.absolute().parent} does not exist")
    return text


_POS_INT = _int_at_least(1)
_SEED = _int_at_least(0)
_TIME = _finite(0.0, strict=True)


def _cmd_info(args: argparse.Namespace) -> int:
    from .geometry import HandGeometry
    from .hand import Hand

    hand = Hand.load(args.hand)
    geo = HandGeometry(hand)
    out = print
    out(f"hand        {hand.name}  ({hand.spec.description})")
    out(f"description {hand.spec.source}")
    out(f"urdf        {hand.urdf_path}")
    out(f"meshes      {hand.mesh_files()[0].parent}  ({len(hand.mesh_files())} files)")
    out(f"geometry    sha256 {geo.hash[:16]}")
    out("")
    out(f"joints ({hand.dof}, canonical order; rad)")
    for i, (n, lo, hi) in enumerate(zip(hand.joint_names, hand.lower, hand.upper)):
        out(f"  {i:2d}  {n:<11s} [{lo:+.3f}, {hi:+.3f}]  {hand.joint_groups[i] or ''}")
    out("")
    out(f"groups ({len(hand.groups)}): {', '.join(hand.groups)}")
    for g in hand.groups:
        out(f"  {g:<7s} {' '.join(hand.spec.groups[g])}")
    out(f"group pairs (self-distance columns): {', '.join(f'{a}-{b}' for a, b in hand.group_pairs)}")
    out("")
    out(f"collision bodies ({len(geo.bodies)}, convex hulls of the URDF meshes)")
    for b in geo.bodies:
        out(f"  {b.name:<15s} {b.group:<7s} {len(b.vertices):4d} vertices  {len(b.planes):4d} faces  bounding radius {b.radius * 1e3:5.1f} mm")
    for c in hand.spec.cuts:
        out(f"  {c.link} cut into {len(c.offsets) + 1} slabs at n.x = {', '.join(f'{o * 1e3:.1f}' for o in c.offsets)} mm, n = {list(c.normal)}")
    out("")
    out(f"self-collision body pairs checked: {len(geo.self_pairs)}; excluded: {len(geo.excluded_pairs)}")
    for a, b in hand.spec.exclude:
        out(f"  excluded  {a} - {b}")
    return 0


def _add_backend(p: argparse.ArgumentParser, workers: str = "all cores") -> None:
    """``--backend``, ``--address`` and ``--workers``: where a long job's tasks run (docs/scale.md)."""
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where the tasks run: local (this machine's processes, the default) or ray (a Ray cluster; "
                        "pip install 'ompl_handnet[ray]')")
    p.add_argument("--address", help="ray: the cluster's address (default: $RAY_ADDRESS; none: a local Ray instance)")
    p.add_argument("--workers", type=_SEED,
                   help=f"local: worker processes (default: {workers}; 0 or 1: in this process); ray: CPUs of a "
                        "local instance")


def _executor(args: argparse.Namespace, default_workers: int | None = None):
    from .executor import make_executor

    workers = args.workers if args.workers is not None else default_workers
    try:
        return make_executor(args.backend, workers=workers, address=args.address)
    except ImportError as e:  # the ray extra is not installed: say which
        raise ValueError(str(e)) from None


def _cmd_dataset(args: argparse.Namespace) -> int:
    from .data import DatasetSpec, generate, load

    spec = DatasetSpec(
        kind=args.kind, n=args.n, seed=args.seed, hand=args.hand, model=args.model,
        balance=None if args.balance in (None, 0) else args.balance, shard_size=args.shard_size,
    )
    with _executor(args) as ex:
        folder = generate(spec, root=args.root, progress=not args.quiet, executor=ex)
    d = load(folder)
    free = float((d.targets.min(axis=1) > 0).mean())
    print(f"{folder}: {len(d)} samples, inputs {d.inputs.shape[1]} ({', '.join(d.metadata['inputs'])}), "
          f"targets {d.targets.shape[1]}, collision-free {free:.1%}")
    return 0


def _cmd_suite(args: argparse.Namespace) -> int:
    from .suite import generate_suite, load_index

    with _executor(args) as ex:
        f = generate_suite(args.family, args.n, args.seed, args.out, hand=args.hand,
                           baseline_limit=args.baseline_limit, progress=not args.quiet, executor=ex)
    index = load_index(f.parent)
    print(f"{f}: {index['n']} {index['family']} problems (seed {index['seed']}), exact baseline median "
          f"{index['median_exact_baseline_s']:.2f} s")
    return 0


def _dataset_folder(data: str, hand: str):
    from pathlib import Path

    from .resources import cache_dir

    p = Path(data)
    if p.is_dir():
        return p
    q = cache_dir("datasets") / hand / data
    if q.is_dir():
        return q
    raise ValueError(f"dataset {data!r} not found (not a folder, nor {q})")


def _models_folder(folder: str | None, hand: str):
    """A model folder, by default the cache's models/<hand>/ (where train writes and export reads)."""
    from pathlib import Path

    from .resources import cache_dir

    return Path(folder) if folder else cache_dir("models", hand)


def _check_device(name: str) -> None:
    import torch

    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError) as e:
        raise ValueError(f"--device {name!r} is not a torch device (e.g. cpu, cuda, cuda:1)") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {name!r}: CUDA is not available here (use cpu)")


def _cmd_train(args: argparse.Namespace) -> int:
    import shlex

    from .data import load
    from .hand import Hand
    from .learn.components import component_name
    from .learn.train import TrainConfig, train_net

    hand = Hand.load(args.hand)
    if args.device is not None:
        _check_device(args.device)
    if args.search:
        return _run_search(args, hand)
    if args.kind is None:
        raise ValueError("train needs a kind (self or object), or --search")
    if args.kind == "object" and not args.model:
        raise ValueError("train object needs --model (e.g. index)")
    if args.kind == "object" and args.architecture not in (None, "mlp"):
        raise ValueError("--architecture pairs is for self-collision networks (object networks are MLPs)")
    data = load(_dataset_folder(args.data, args.hand), hand)
    kind = data.metadata["spec"]["kind"]
    if kind != args.kind or (kind == "object" and data.metadata["spec"]["model"] != args.model):
        raise ValueError(f"dataset {args.data} is a {kind} dataset of model {data.metadata['spec'].get('model')}, "
                         f"not {args.kind} {args.model or ''}")
    arch = args.architecture or ("pairs" if kind == "self" else "mlp")
    default_hidden = {"pairs": [96, 64, 32], "mlp": [350, 175, 90] if kind == "self" else [250, 130, 50]}[arch]
    cfg = TrainConfig(hidden=args.hidden or default_hidden, architecture=arch,
                      epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                      loss_weights=tuple(args.w), seed=args.seed, max_samples=args.max_samples, device=args.device)
    name = component_name(kind, args.model)
    out = _models_folder(args.out, args.hand)
    net, report = train_net(data, cfg, hand, out, name, progress=not args.quiet)
    report["command"] = "ompl-handnet " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    import json

    (out / f"{name}_report.json").write_text(json.dumps(report, indent=1, default=str))
    last = report["history"][report["best_epoch"] - 1]
    print(f"{out / name}.pt: best epoch {report['best_epoch']}, validation accuracy {last['val_accuracy']:.4f}, "
          f"FP {last['val_fp']:.4f}, FN {last['val_fn']:.4f}, mean |error| {last['val_mae_mm']:.3f} mm, "
          f"{report['train_time_s']:.0f} s")
    return 0


def _run_search(args: argparse.Namespace, hand) -> int:
    import json
    from pathlib import Path

    from .data import load
    from .learn.search import search_weights, search_widths

    data = load(_dataset_folder(args.data, hand.name), hand)
    if data.metadata["spec"]["kind"] != "self":
        raise ValueError("the searches run on a self-collision dataset")
    out = Path(args.out or "docs/images")
    out.mkdir(parents=True, exist_ok=True)
    n = args.max_samples or 200_000
    result = {}
    with _executor(args) as ex:
        if args.search in ("widths", "both"):
            result["widths"] = search_widths(data, hand, out, n=n, progress=not args.quiet, executor=ex)
            best = max(result["widths"], key=lambda k: result["widths"][k]["mean"])
            print(f"widths: best mean accuracy {result['widths'][best]['mean']:.4f} with {best}; "
                  + ", ".join(f"{k}: {v['mean']:.4f}±{v['std']:.4f}" for k, v in result["widths"].items()))
        if args.search in ("weights", "both"):
            result["weights"] = search_weights(data, hand, out, n=n, progress=not args.quiet, executor=ex)
            b = result["weights"]["best"]
            print(f"loss weights: lowest held-out FP {100 * b['fp']:.3f} % at w2 = {b['w2']}, w3 = {b['w3']}")
    (out / f"search_{args.search}.json").write_text(json.dumps(result, indent=1))
    print(f"figures and search_{args.search}.json written to {out}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from .hand import Hand
    from .learn.components import assemble

    hand = Hand.load(args.hand)
    base = None
    if args.base:
        from .learn.model import DistanceModel

        base = DistanceModel.load(args.base, hand=hand)
    model = assemble(hand, _models_folder(args.models, hand.name), base)
    path = model.save(args.weights)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


def _cmd_mirror(args: argparse.Namespace) -> int:
    from .learn.mirror import mirror_model
    from .learn.model import DistanceModel

    source = DistanceModel.load(args.weights)
    model = mirror_model(source, args.hand)
    path = model.save(args.out)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB): {model.hand.name}, mirrored from {source.path.name}; "
          f"evaluate it on {model.hand.name}'s own held-out data (ompl-handnet evaluate --weights {path} ...)")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .data import load
    from .groundtruth import GroundTruth
    from .learn.evaluate import PAPER, evaluate_component, evaluation_markdown
    from .learn.figures import FIST, cspace_slice
    from .learn.model import DistanceModel
    from .learn.networks import architecture

    model = DistanceModel.load(args.weights, precision=args.precision)
    hand = model.hand
    other = DistanceModel.load(args.baseline, hand=hand, precision=args.precision) if args.baseline else None
    data = {"self": args.self_data}
    if args.self_uniform_data:
        data["self@uniform"] = args.self_uniform_data
    self_sets = dict(data)
    for item in args.object_data or []:
        if "=" not in item:
            raise ValueError(f"--object-data takes MODEL=DATASET, got {item!r}")
        m, d = item.split("=", 1)
        if m not in hand.spec.object_models:
            raise ValueError(f"--object-data {item!r}: unknown object model {m!r}; {hand.name} has "
                             f"{', '.join(hand.spec.object_models)}")
        if not d:
            raise ValueError(f"--object-data {item!r}: no dataset after '='")
        data[f"object.{m}"] = d
    results = {}
    for comp, name in data.items():
        data = load(_dataset_folder(name, hand.name), hand)
        results[comp] = evaluate_component(model, comp.split("@")[0], data)  # "self@uniform": the self net
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    margin = max(r["margin_fp_1e-4"] for r in results.values())
    figures = {}
    if args.figures:
        gt = GroundTruth(hand)
        (out / "images").mkdir(exist_ok=True)
        for label, joints in [("middle", (4, 5)), ("thumb", (12, 14))]:
            f = out / "images" / f"cspace_{label}.png"
            figures[label] = cspace_slice(model, gt, FIST, joints, f,
                                          title=f"self-collision C-space slice around the closed hand: {label} "
                                                f"{hand.joint_names[joints[0]]} / {hand.joint_names[joints[1]]}")
            figures[label]["file"] = str(f.relative_to(out))
    report = {"weights": str(args.weights), "hand": hand.name, "precision": args.precision, "results": results, "paper": PAPER,
              "safety_margin": margin, "cspace_slices": figures, "self_architecture": architecture(model.networks["self"])}
    if other is not None:  # another file's self network on the same self-collision sets: a reported baseline row
        report["baseline"] = {"weights": Path(args.baseline).name, "self": architecture(other.networks["self"]),
                              "results": {c: evaluate_component(other, "self", load(_dataset_folder(data_name, hand.name), hand))
                                          for c, data_name in self_sets.items()}}
    (out / f"{args.name}.json").write_text(json.dumps(report, indent=1))
    (out / f"{args.name}.md").write_text(evaluation_markdown(report))
    print(evaluation_markdown(report))
    if args.store:
        model.save(args.weights, {"evaluation": results, "safety_margin": margin})
        print(f"stored evaluation and safety margin {margin * 1e3:.2f} mm in {args.weights}")
    return 0


def _load_problem(args):
    from .planning import problems
    from .planning.scenefile import load_problem_file

    if args.problem_file:
        P = load_problem_file(args.problem_file, hand=args.hand)
        return P.start, P.goal, P.scene_at(0), P.joints, P.d_safe
    builders = {"open_hand_to_fist": problems.open_hand_to_fist, "middle_finger_2d": problems.middle_finger_2d}
    if args.problem not in builders:
        raise ValueError(f"unknown problem {args.problem!r}; built-in: {', '.join(builders)}")
    P = builders[args.problem]()
    return P.start, P.goal, P.scene_at(0), P.joints, P.d_safe


def _cmd_plan(args: argparse.Namespace) -> int:
    import numpy as np

    from .planning import plan, planner_names

    if args.planner not in planner_names():
        raise ValueError(f"unknown planner {args.planner!r}; known: {', '.join(planner_names())}")
    start, goal, scene, joints, d_safe = _load_problem(args)
    r = plan(start, goal, scene, planner=args.planner, time_limit=args.time_limit, d_safe=d_safe,
             joints=joints, seed=args.seed, hand=args.hand, checker=args.checker, simplify=args.simplify)
    print(f"{r.planner}: {r.status}; solved {r.solved}, verified collision-free on the exact geometry "
          f"{r.exact_valid} (min exact distance {r.min_exact_distance * 1e3:.2f} mm); {len(r.path)} waypoints, "
          f"length {r.length:.2f} rad, {r.time:.2f} s" + (f" (simplified in {r.simplify_time:.2f} s)" if args.simplify else ""))
    if args.out:
        np.savetxt(args.out, r.path, delimiter=",", header=",".join(f"joint_{i}.0" for i in range(r.path.shape[1])))
        print(f"path written to {args.out} (CSV, rad, canonical joint order)")
    return 0 if r.exact_valid else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    from .sim.demo import run_demo

    s = run_demo(args.out, seed=args.seed, time_limit=args.time_limit, hand_name=args.hand)
    ok = s["exact_valid"] and s["simulation"]["steps_with_object_contact"] == 0 and s["simulation"]["steps_with_self_contact"] == 0
    return 0 if ok else 1


def _cmd_sim(args: argparse.Namespace) -> int:
    import json

    from .sim.scenarios import run_scenario

    s = run_scenario(args.scenario, args.out, steps=args.steps)
    print(json.dumps(s, indent=2, default=float))
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from .benchmark import load_config, run_benchmark

    cfg = load_config(args.config)  # errors name the line before anything runs
    with _executor(args, default_workers=1 if args.backend == "local" else None) as ex:
        r = run_benchmark(cfg, runs=args.runs, time_limit=args.time_limit, out=args.out, steps=args.steps,
                          quiet=args.quiet, problems=args.problems, executor=ex, run_block=args.run_block,
                          split=args.split)
    per_label: dict = {}  # a suite has one experiment per problem: one line per planner
    for k, v in r["summary"].items():
        key = k.split("/", 1)[1] if cfg.suite is not None else k
        agg = per_label.setdefault(key, {"ok": 0.0, "runs": 0, "crashed": 0, "experiments": 0})
        agg["ok"] += v["success"] * v["runs"]
        agg["runs"] += v["runs"]
        agg["crashed"] += v.get("crashed", 0)
        agg["experiments"] += 1
    for k, a in per_label.items():
        crashed = f", {a['crashed']} crashed" if a["crashed"] else ""
        over = f" in {a['experiments']} problems" if cfg.suite is not None else ""
        print(f"{k}: verified success {a['ok'] / max(a['runs'], 1):.2f} over {a['runs']} runs{over}{crashed}")
    folders = sorted({str(p.parent) for p in r["logs"]})
    print(f"database {r['db']} (OMPL logs: {len(r['logs'])} in {', '.join(folders)}); {r['wall_s']:.0f} s")
    for k in r.get("crashed", []):
        v = r["summary"][k]
        print(f"ompl-handnet: error: planner {k} crashed in {v['crashed']} of {v['runs']} runs and never succeeded "
              f"(its exceptions are logged above; runs in {v['log']})", file=sys.stderr)
    return 1 if r.get("crashed") else 0


def _cmd_spheres(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .geometry import HandGeometry
    from .hand import Hand
    from .spheres import FLAVOURS, fit_spheres, sphere_file, write_spheres

    hand = Hand.load(args.hand)
    geo = HandGeometry(hand)
    for flavour in (FLAVOURS if args.flavour == "both" else (args.flavour,)):
        model = fit_spheres(geo, flavour, seed=args.seed,
                            progress=None if args.quiet else (lambda name, k: print(f"  {name}: {k} spheres", flush=True)))
        path = Path(args.out) / sphere_file(hand, flavour).name if args.out else sphere_file(hand, flavour)
        write_spheres(model, path)
        print(f"{flavour}: {len(model['spheres'])} spheres -> {path}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .benchmark import plot_database
    from .benchmark.plot import check_database

    db = check_database(args.db)  # before any output folder is made
    files = plot_database(db, args.out or db.parent)
    print("\n".join(str(f) for f in files))
    return 0


def _cmd_planners(args: argparse.Namespace) -> int:
    from .planning.planners import OMPL_PLANNERS, PYTHON_PLANNERS, is_online

    names = [args.name] if args.name else list(PYTHON_PLANNERS)
    if args.name and args.name not in PYTHON_PLANNERS:
        if args.name in OMPL_PLANNERS:
            print(f"{args.name} is OMPL's: its parameters are its setters without 'set' (range=0.5 calls setRange)")
            return 0
        raise ValueError(f"unknown planner {args.name!r}; known: {', '.join((*PYTHON_PLANNERS, *OMPL_PLANNERS))}")
    for name in names:
        rows = PYTHON_PLANNERS[name].Settings.describe()
        print(f"{name}{'  (online: update, step)' if is_online(name) else ''}")
        w = max(len(r[0]) for r in rows)
        for k, default, rng, doc in rows:
            print(f"  {k:<{w}}  {default!s:<8} {rng:<14} {doc}")
        print()
    if not args.name:
        print(f"OMPL's, with their setters as parameters: {', '.join(OMPL_PLANNERS)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="ompl-handnet", description="Collision-free finger motion planning for multi-fingered hands.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="print the hand: joints, limits, groups, collision bodies, excluded pairs, files")
    info.add_argument("hand", nargs="?", default="allegro_left", help="hand name or path to a hand.toml (default: allegro_left)")
    info.set_defaults(func=_cmd_info)
    pn = sub.add_parser("planners", help="list the planners and their parameters (default, range, meaning)")
    pn.add_argument("name", nargs="?", help="one planner (default: all)")
    pn.set_defaults(func=_cmd_planners)

    dset = sub.add_parser("dataset", help="generate a dataset of exact distances (resumable; cache folder)",
                          description="Generate a dataset of exact signed distances into the cache folder "
                                      "($OMPL_HANDNET_CACHE or ~/.cache/ompl_handnet). Rerunning the same "
                                      "command resumes an interrupted generation.")
    dset.add_argument("kind", choices=["self", "object"], help="self-collision or hand-object")
    dset.add_argument("--n", type=_POS_INT, required=True, help="number of samples")
    dset.add_argument("--seed", type=_SEED, default=0, help="base seed (use another seed for a held-out set)")
    dset.add_argument("--model", help="object model: a key of the hand's object_models (palm, thumb, index)")
    dset.add_argument("--hand", default="allegro_left")
    dset.add_argument("--balance", type=_finite(0.0, maximum=1.0), default=0.5,
                      help="self: fraction of collision-free samples (0: none)")
    dset.add_argument("--shard-size", type=_POS_INT, default=50_000)
    dset.add_argument("--root", type=_folder, help="dataset root folder (default: the cache folder)")
    _add_backend(dset)
    dset.add_argument("--quiet", action="store_true", help="no progress bar")
    dset.set_defaults(func=_cmd_dataset)

    su = sub.add_parser("suite", help="problem suites: generate a family of planning problems (resumable)")
    su_sub = su.add_subparsers(dest="suite_command", required=True)
    sg = su_sub.add_parser("generate", help="generate N problems of a family with exact baselines",
                           description="Draw problems of FAMILY from seed S, keep those that are real planning "
                                       "problems (start and goal free with the margin, the straight segment "
                                       "not, solved by OMPL's RRTConnect with the exact checker) into --out "
                                       "(one scene file each, and index.json). Rerunning resumes.")
    sg.add_argument("family", help="fist16, cloud16, random16, regrasp8, finger2 or dynamic16 (docs/suite.md)")
    sg.add_argument("--n", type=_POS_INT, required=True, help="number of problems")
    sg.add_argument("--seed", type=_SEED, default=0, help="seed (the shipped splits: train 0, test 1)")
    sg.add_argument("--out", type=_folder, required=True, help="output folder")
    sg.add_argument("--hand", default="allegro_left")
    sg.add_argument("--baseline-limit", type=_finite(0.0, strict=True), default=60.0,
                    help="s: the exact RRTConnect baseline must solve a problem within this (default 60)")
    _add_backend(sg)
    sg.add_argument("--quiet", action="store_true", help="no progress bar")
    sg.set_defaults(func=_cmd_suite)

    tr = sub.add_parser("train", help="train one distance network (self or one object model)",
                        description="Train a network on a dataset (a folder or a dataset name in the cache). "
                                    "Writes <component>.pt, a JSON report and a PNG of the curves to --out "
                                    "(default: the cache's models/<hand>/).")
    tr.add_argument("kind", nargs="?", choices=["self", "object"])
    tr.add_argument("--search", choices=["widths", "weights", "both"],
                    help="run the paper's layer-width and/or loss-weight search (reduced budget) instead")
    tr.add_argument("--data", required=True, help="dataset folder or name (e.g. self-n2000000-s0)")
    tr.add_argument("--model", help="object model (palm, thumb, index)")
    tr.add_argument("--hand", default="allegro_left")
    tr.add_argument("--architecture", choices=["pairs", "mlp"],
                    help="self: pairs (one network per group pair on its joints, the shipped model; the default) "
                         "or mlp (one network, the paper's)")
    tr.add_argument("--hidden", type=_POS_INT, nargs="+",
                    help="hidden widths (default: self pairs 96 64 32, self mlp 350 175 90, object 250 130 50)")
    tr.add_argument("--epochs", type=_POS_INT, default=100)
    tr.add_argument("--batch-size", type=_POS_INT, default=4096)
    tr.add_argument("--lr", type=_finite(0.0, strict=True), default=2e-3, help="peak learning rate (one-cycle schedule)")
    tr.add_argument("--w", type=_finite(0.0), nargs=3, default=[0.1, 6.0, 4.0], metavar=("W1", "W2", "W3"),
                    help="loss weights of the paper's Table II")
    tr.add_argument("--max-samples", type=_POS_INT, help="train on a random subset")
    tr.add_argument("--seed", type=_SEED, default=0)
    tr.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    tr.add_argument("--out", type=_folder, help="model folder")
    tr.add_argument("--quiet", action="store_true")
    _add_backend(tr, workers="all cores, one search trial each")
    tr.set_defaults(func=_cmd_train)

    ex = sub.add_parser("export", help="assemble trained components into one weights file")
    ex.add_argument("--hand", default="allegro_left")
    ex.add_argument("--models", help="model folder (default: the cache's models/<hand>/)")
    ex.add_argument("--weights", type=_out_file, required=True, help="output .safetensors file")
    ex.add_argument("--base", help="weights file (or shipped name) whose networks fill in the components the "
                                   "model folder lacks (retrain one, keep the others)")
    ex.set_defaults(func=_cmd_export)

    mi = sub.add_parser("mirror", help="a mirror-image hand's weights from the other hand's (no training)",
                        description="Write the learned model of a hand declared as another's mirror image "
                                    "([mirror] in its hand.toml, e.g. allegro_right) from that hand's weights: "
                                    "the same networks with mirrored first layers (docs/models.md).")
    mi.add_argument("--weights", default="allegro_left", help="the mirrored hand's weights: hand name (shipped) or file")
    mi.add_argument("--hand", default="allegro_right", help="the mirror-image hand (name or hand.toml)")
    mi.add_argument("--out", type=_out_file, required=True, help="output .safetensors file")
    mi.set_defaults(func=_cmd_mirror)

    ev = sub.add_parser("evaluate", help="evaluate a DistanceModel on held-out data (paper Tables III-IV)")
    ev.add_argument("--weights", default="allegro_left", help="hand name (shipped weights) or weights file")
    ev.add_argument("--self-data", required=True, help="held-out self-collision dataset (balanced, as the paper's)")
    ev.add_argument("--self-uniform-data", help="a second held-out self-collision dataset, uniform (--balance 0)")
    ev.add_argument("--object-data", nargs="*", metavar="MODEL=DATASET", help="held-out object datasets")
    ev.add_argument("--out", type=_folder, default="docs", help="folder for NAME.{json,md} and images/")
    ev.add_argument("--name", default="model_evaluation", help="report file name without suffix (default: model_evaluation)")
    ev.add_argument("--figures", action="store_true", help="also draw the C-space slices")
    ev.add_argument("--store", action="store_true", help="store the figures and safety margin in the weights file")
    ev.add_argument("--baseline", help="another weights file whose self network is evaluated on the same self sets "
                                       "and reported as a baseline row (e.g. the paper's single network)")
    ev.add_argument("--precision", default="float32", choices=["float32", "bfloat16"],
                    help="evaluate the model as run in this precision")
    ev.set_defaults(func=_cmd_evaluate)

    pl = sub.add_parser("plan", help="plan a collision-free path (verified on the exact geometry)",
                        description="Plan from start to goal. A problem file is JSON: {\"start\": [16 rad], "
                                    "\"goal\": [16 rad], \"obstacles\": {\"points\": [[x, y, z], ...], "
                                    "\"radii\": [...]}, \"joints\": [active joints, optional], \"d_safe\": 0.005}; unknown keys "
                                    "and malformed values are errors (exit status 2). "
                                    "Exit status 0 only for a path verified collision-free.")
    pl.add_argument("problem_file", nargs="?", help="JSON problem file")
    pl.add_argument("--problem", default="open_hand_to_fist", help="built-in problem when no file is given")
    pl.add_argument("--planner", default="DSRRTstar")
    pl.add_argument("--time-limit", type=_TIME, default=5.0)
    pl.add_argument("--seed", type=_SEED)
    pl.add_argument("--hand", default="allegro_left")
    pl.add_argument("--checker", default="learned",
                    help="validity checker: learned (default), refined (the model, exact within 3 mm of d_safe), "
                         "exact, spheres:coarse or spheres:covering")
    pl.add_argument("--simplify", action="store_true",
                    help="simplify the solution with OMPL's path simplifier before verifying it (plan(simplify=True))")
    pl.add_argument("--out", type=_out_file, help="write the path as CSV")
    pl.set_defaults(func=_cmd_plan)

    de = sub.add_parser("demo", help="plan open hand -> fist with DSRRTstar, verify, execute in MuJoCo, write demo.png/gif",
                        description="The main job on the shipped model: plan the 16-D open hand -> fist problem "
                                    "(four obstacles, self-collision) with DSRRTstar, verify the path on the exact "
                                    "geometry, execute it in MuJoCo at 200 Hz and write demo.png, demo.gif and "
                                    "demo.json. Exit status 0 when the path verifies and the simulation has no contact.")
    de.add_argument("--out", type=_folder, default="demo_out", help="output folder (default: ./demo_out)")
    de.add_argument("--seed", type=_SEED, default=1)
    de.add_argument("--time-limit", type=_TIME, default=30.0)
    de.add_argument("--hand", default="allegro_left",
                    help="allegro_left (default) or allegro_right (the scene mirrored onto the right hand)")
    de.set_defaults(func=_cmd_demo)

    si = sub.add_parser("sim", help="run one of the paper's experiments in MuJoCo (headless) and write frames, GIF, JSON",
                        description="Scenarios: reactive (glue stick pushed at the hand, 200 Hz DS + gradient "
                                    "controller), regrasp (8-D grasp change), rope (DSRRTstar's online loop around a "
                                    "moving rope), sliding (fingertip sliding on three objects).")
    si.add_argument("scenario", choices=["reactive", "regrasp", "rope", "sliding"])
    si.add_argument("--out", type=_folder, default="sim_out", help="output folder (default: ./sim_out)")
    si.add_argument("--steps", type=_POS_INT, help="limit the control steps (a short form)")
    si.set_defaults(func=_cmd_sim)

    be = sub.add_parser("benchmark", help="run an OMPL-style benchmark config into OMPL's log and SQLite database",
                        description="Run every planner of a benchmark config (benchmarks/configs/*.cfg) through "
                                    "ompl.tools.Benchmark, verify every solution on the exact geometry, write OMPL's "
                                    ".log and convert it with ompl_benchmark_statistics into a database (Planner "
                                    "Arena reads it). Dynamic scenes add the replanning table.")
    be.add_argument("config", help="benchmark config (.cfg)")
    be.add_argument("--runs", type=_POS_INT, help="override run_count")
    be.add_argument("--time-limit", type=_TIME, help="override time_limit (s)")
    be.add_argument("--steps", type=_POS_INT, help="override dynamic_steps")
    be.add_argument("--problems", type=_POS_INT, help="a suite config: only its first N problems")
    be.add_argument("--out", type=_folder, help="output folder (default: benchmarks/results)")
    be.add_argument("--quiet", action="store_true")
    _add_backend(be, workers="1, one run at a time, so that runs do not compete for the CPU")
    be.add_argument("--run-block", type=_POS_INT,
                    help="runs per task (default 1; the database depends on it, not on the backend)")
    be.add_argument("--split", choices=SPLITS, default="experiment",
                    help="a task holds the planners of one problem and checker (experiment, the default) or one "
                         "planner (more, smaller tasks; the same database)")
    be.set_defaults(func=_cmd_benchmark)

    pt = sub.add_parser("plot", help="figures (PNG/PDF) and the paper-style Markdown table of a benchmark database")
    pt.add_argument("db", help="benchmark database (.db)")
    pt.add_argument("--out", type=_folder, help="output folder (default: the database's folder)")
    pt.set_defaults(func=_cmd_plot)

    sp = sub.add_parser("spheres", help="sphere models of the hand (the peers' way): fit them to the collision hulls")
    sp_sub = sp.add_subparsers(dest="spheres_command", required=True)
    sf = sp_sub.add_parser("fit", help="fit the coarse and/or covering sphere model into robots/<hand>/spheres_<flavour>.toml",
                           description="Fit sphere models to the hand's convex collision hulls: 'coarse' (the peers' "
                                       "density, the palm as one sphere) and 'covering' (every hull inside its spheres, "
                                       "certified on samples). Writes robots/<hand>/spheres_<flavour>.toml (docs/hand.md).")
    sf.add_argument("hand", nargs="?", default="allegro_left", help="hand name or path to a hand.toml (default: allegro_left)")
    sf.add_argument("--flavour", choices=("coarse", "covering", "both"), default="both")
    sf.add_argument("--seed", type=_SEED, default=0)
    sf.add_argument("--out", type=_folder, help="output folder (default: the hand's folder under robots/)")
    sf.add_argument("--quiet", action="store_true")
    sf.set_defaults(func=_cmd_spheres)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:  # bad input: a clear message, no traceback
        print(f"ompl-handnet: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        return 0
    except KeyboardInterrupt:
        print("ompl-handnet: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
