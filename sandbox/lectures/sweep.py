"""Sweeps and batch runs: several scenes times ``--sweep key.path=v1,v2,...``, run in parallel.

Each *variant* is one scene file with its ``--set`` overrides plus one value of every sweep
(several sweeps multiply). A run is the command itself on that variant: the parsed
arguments, with the variant's scene and overrides and outputs in a temporary folder, go to
:func:`sandbox.commandline.run` in a worker, and the files it wrote come back as bytes, so a run on
another machine (a Ray cluster) leaves its outputs on the machine that asked. Runs go to

- this process, one after another (``--jobs 1``, or a single run);
- worker processes on this machine (``--jobs N``, default: the cores), started fresh
  (``spawn``: no Taichi runtime is shared with a fork);
- tasks on a Ray cluster (``--ray auto`` or ``--ray ADDRESS``; the ``ray`` extra; the
  workers must be able to import cloth-sandbox, and plugins named by file path must exist there).

The same arguments give the same kernels and the same operations in the same order, so
results are bit for bit those of a serial run (on the CPU, where this project's small
systems run their loops serially). A failing run is reported with its parameters and does
not stop the others; the exit code is that of the first run that failed.
"""

from __future__ import annotations

import itertools
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["parse_sweep", "Variant", "variants", "RunResult", "run_variants", "output_for"]


def _split_values(text: str) -> list[str]:
    """``a,b,[1,2],{x: 1}`` → four values: commas inside brackets, braces or quotes do not split."""
    values, depth, quote, start = [], 0, None, 0
    for k, c in enumerate(text):
        if quote:
            quote = None if c == quote else quote
        elif c in "'\"":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            values.append(text[start:k])
            start = k + 1
    values.append(text[start:])
    return [v.strip() for v in values]


def parse_sweep(text: str) -> tuple[str, list[str]]:
    """``"bodies.0.mass=1,2"`` → ``("bodies.0.mass", ["1", "2"])``; each value read as YAML.

    Raises:
        SceneError: naming the key and what was expected (``key.path=v1,v2,...``, a value per
            comma, values YAML can read).
    """
    from ..scene import SceneError, SceneIssue
    from ..scene.overrides import parse_override

    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SceneError([SceneIssue("", f"--sweep '{text[:80]}': expected key.path=v1,v2,..., "
                                         "e.g. --sweep dt=1e-3,2e-3 or --sweep bodies.0.springs.structural.ks=500,1000")])
    values = _split_values(raw)
    if any(not v for v in values):
        raise SceneError([SceneIssue(key, f"--sweep {key}: expected comma-separated values such as "
                                          f"{key}=1,2,4; got '{raw[:80]}' (a value is empty)")])
    for value in values:
        try:
            parse_override(f"{key}={value}")
        except SceneError as exc:
            raise SceneError([SceneIssue(i.path, f"--sweep {key}: {i.message}") for i in exc.issues]) from None
    return key, values


@dataclass(frozen=True)
class Variant:
    """One run's scene: a file and its overrides (the ``--set`` ones first, then the sweep's)."""

    scene: Path
    overrides: tuple[str, ...]
    sweep: tuple[tuple[str, str], ...] = ()  # (key, value) of this variant's sweep values
    several_scenes: bool = False

    @property
    def label(self) -> str:
        """What tells this variant from the others: the scene's stem (with several scenes) and the sweep."""
        parts = [self.scene.stem] if self.several_scenes else []
        parts += [f"{key.rpartition('.')[2]}={value}" for key, value in self.sweep]
        return ",".join(parts)

    def describe(self) -> str:
        sweep = " ".join(f"{k}={v}" for k, v in self.sweep)
        return f"{self.scene}" + (f" with {sweep}" if sweep else "")


def variants(scenes: list[Path], sets: list[str], sweeps: list[str], precision=None, limits=None) -> list[Variant]:
    """Every scene times every combination of sweep values, each loaded once here to check it.

    Raises:
        SceneError: for a bad sweep, or a variant the schema refuses (naming the sweep's key and value).
    """
    from ..scene import SceneError, SceneIssue, load_scene

    parsed = [parse_sweep(text) for text in sweeps]
    keys = [key for key, _ in parsed]
    twice = sorted({key for key in keys if keys.count(key) > 1})
    if twice:
        raise SceneError([SceneIssue(twice[0], f"--sweep {twice[0]} is given more than once: put every value "
                                               "in one --sweep KEY=V1,V2,...")])
    out = []
    for scene in scenes:
        for values in itertools.product(*[vals for _, vals in parsed]):
            sweep = tuple(zip(keys, values))
            overrides = tuple(sets) + tuple(f"{k}={v}" for k, v in sweep)
            try:
                load_scene(scene, list(overrides), precision=precision, limits=limits)
            except SceneError as exc:
                if not sweep:
                    raise
                where = ", ".join(f"--sweep {k}={v}" for k, v in sweep)
                raise SceneError([i._replace(message=f"{i.message} (with {where})") for i in exc.issues]) from None
            out.append(Variant(scene, overrides, sweep, len(scenes) > 1))
    return out


def output_for(target: Path, variant: Variant, count: int) -> Path:
    """``target`` for a lone run; ``STEM_LABEL.SUFFIX`` beside it for one of several."""
    if count <= 1 or not variant.label:
        return target
    label = re.sub(r"[^A-Za-z0-9._=+-]+", "_", variant.label)
    return target.with_name(f"{target.stem}_{label}{target.suffix}")


@dataclass
class RunResult:
    """What a run gave back: its exit code, what it printed, the files it wrote (name → bytes)."""

    code: int
    stdout: str
    stderr: str
    files: dict[str, bytes] = field(default_factory=dict)


def run_one(args, scene_text: bytes, scene_name: str, overrides: tuple[str, ...], outputs: dict[str, str]):
    """Run the command of ``args`` on one variant, in a temporary folder; returns a :class:`RunResult`.

    Args:
        args: the parsed arguments (a copy is changed: scene, overrides, output attributes).
        scene_text: the scene file's bytes (so that a run on another machine needs no shared disk).
        outputs: attribute of ``args`` (``output``, ``csv``) → the path the caller will write it to
            (the run writes a file of that name in its folder; its messages name the caller's path).
    """
    import argparse
    import contextlib
    import io
    import tempfile

    import taichi  # noqa: F401  imported with the real stdout: under a redirect it logs a line about it

    from ..commandline import run as run_command

    with tempfile.TemporaryDirectory(prefix="cloth-sandbox-run-") as tmp:
        folder = Path(tmp)
        scene = folder / scene_name
        scene.write_bytes(scene_text)
        run = argparse.Namespace(**vars(args))
        run.overrides, run.sweep, run.jobs, run.ray = list(overrides), [], 1, None
        run.scenes, run.scene, run.more_scenes = [scene], scene, []
        local = {attribute: folder / Path(path).name for attribute, path in outputs.items()}
        for attribute, path in local.items():
            setattr(run, attribute, path)
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = run_command(run)
        files = {attribute: path.read_bytes() for attribute, path in local.items() if path.is_file()}
        text = []
        for stream in (out, err):
            value = stream.getvalue()
            for attribute, path in local.items():
                value = value.replace(str(path), str(outputs[attribute]))
            text.append(value.replace(str(scene), scene_name))
    return RunResult(code, text[0], text[1], files)


def _progress(total: int, quiet: bool):
    # rich comes with Taichi; it draws one bar on a terminal and stays silent elsewhere
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from rich.console import Console

    return Progress(TextColumn("runs"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    console=Console(stderr=True), disable=quiet or not sys.stderr.isatty())


def run_variants(args, variant_list: list[Variant], outputs: list[dict], jobs: int | None,
                 ray_address: str | None, quiet: bool = False):
    """Run every variant; ``[(variant, RunResult)]`` in the order of the list.

    Args:
        outputs: per variant, attribute of ``args`` → the path its file is to be written to.
    """
    payloads = [(args, v.scene.read_bytes(), v.scene.name, v.overrides, {a: str(p) for a, p in paths.items()})
                for v, paths in zip(variant_list, outputs)]
    jobs = jobs or os.cpu_count() or 1
    with _progress(len(payloads), quiet) as progress:
        bar = progress.add_task("runs", total=len(payloads))
        if ray_address is not None:
            results = _on_ray(payloads, ray_address, lambda: progress.advance(bar))
        elif jobs <= 1 or len(payloads) == 1:
            results = []
            for payload in payloads:
                results.append(run_one(*payload))
                progress.advance(bar)
        else:
            results = _in_processes(payloads, min(jobs, len(payloads)), lambda: progress.advance(bar))
    return list(zip(variant_list, results))


def _in_processes(payloads, jobs: int, tick):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")  # a fresh interpreter: no Taichi state from a fork
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        futures = [pool.submit(run_one, *payload) for payload in payloads]
        for future in futures:
            future.add_done_callback(lambda _: tick())
        return [future.result() for future in futures]


def _on_ray(payloads, address: str, tick):
    from .common import require

    ray = require("ray", "ray", "--ray")
    if not ray.is_initialized():
        try:
            ray.init(address=address, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            from ..viewer.video import OutputError

            raise OutputError(f"--ray {address}: cannot reach a Ray cluster there ({exc}); start one with "
                              "'ray start --head', or give its address (ray://HOST:10001 or HOST:6379)") from None
    remote = ray.remote(run_one)
    refs = [remote.remote(*payload) for payload in payloads]
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        tick()
    return ray.get(refs)
