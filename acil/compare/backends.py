"""Running the unfinished runs of a grid: in this process, a local process pool, or Ray."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from acgym.errors import ACILError
from acil.compare.config import RESULT_FILE, CompareConfig, RunSpec, grid
from acil.compare.data import check_data
from acil.compare.execute import execute_run


def _execute_packed(args: tuple[RunSpec, CompareConfig]) -> dict[str, Any]:
    return execute_run(*args)


def run_grid(config: CompareConfig, progress: bool = True) -> list[dict[str, Any]]:
    """Run every unfinished run of the grid; returns one status dict per run (grid order).

    Raises:
        DatasetError: a dataset of the grid is missing (checked before anything runs).
        ACILError: ``backend="ray"`` without Ray installed.
    """
    check_data(config)
    specs = grid(config)
    todo = [s for s in specs if not (Path(config.out) / s.folder / RESULT_FILE).exists()]
    statuses = {s: {"status": "skipped", "folder": str(Path(config.out) / s.folder)}
                for s in specs if s not in todo}
    if progress:
        print(f"compare: {len(specs)} runs, {len(specs) - len(todo)} finished, "
              f"{len(todo)} to run ({config.backend}, {config.workers} workers)", flush=True)
    if todo:
        if config.backend == "ray":
            results = _run_ray(todo, config)
        elif config.workers == 1 or len(todo) == 1:
            results = []
            for spec in todo:
                results.append(execute_run(spec, config))
                if progress:
                    print(f"  {results[-1]['status']}: {spec.folder}", flush=True)
        else:
            results = _run_pool(todo, config, progress)
        statuses.update(zip(todo, results))
    out = [statuses[s] | {"run": asdict(s)} for s in specs]
    if progress:
        for r in out:
            if r["status"] in ("failed", "busy"):
                print(f"  {r['status']}: {r['folder']}: {r.get('error')}", flush=True)
    return out


def _run_pool(todo: list[RunSpec], config: CompareConfig, progress: bool) -> list[dict]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(config.workers, len(todo)),
                             mp_context=ctx) as pool:
        futures = [pool.submit(_execute_packed, (s, config)) for s in todo]
        results = []
        for spec, fut in zip(todo, futures):
            results.append(fut.result())
            if progress:
                print(f"  {results[-1]['status']}: {spec.folder}", flush=True)
    return results


def _run_ray(todo: list[RunSpec], config: CompareConfig) -> list[dict]:
    try:
        import ray
    except ImportError as exc:
        raise ACILError(
            "--backend ray needs Ray, which is not installed; pip install 'acil[ray]' (or "
            "'ray>=2.9'), or use the default local backend"
        ) from exc
    if not ray.is_initialized():
        ray.init(address=config.ray_address, ignore_reinit_error=True)
    remote = ray.remote(num_cpus=1)(execute_run)
    return ray.get([remote.remote(s, config) for s in todo])


