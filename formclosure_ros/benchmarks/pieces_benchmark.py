"""Benchmark of meshes of many separate pieces: ``python -m formclosure_ros.benchmarks.pieces_benchmark``
(``--quick``: fewer, smaller cases).

Prints, for the clean-up of :func:`formclosure_ros.geometry.surface.object_surface`:

* the time to refuse 10,000 and 100,000 one-triangle pieces over ``max_pieces`` (256, the node's
  default), as arrays (``object_from_arrays``) and as a binary STL file (``load_object``);
* the cost per piece below the limit: pieces that do not touch (refused after the clean-up, as before the
  limit), boxes overlapping in a row (one union), and boxes in a row across gaps of 1e-5 (the gap
  closing of a convex decomposition, the dearest path), each as the time of the whole load divided by
  the pieces;
* how late a cancel set from another thread stops the clean-up of 300 pieces across gaps.

Times are single runs, on whatever the machine is doing.  This is a benchmark, not a test: it asserts
nothing.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time

import numpy as np
import trimesh

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError, PlanningStopped
from formclosure_ros.geometry.mesh import load_object, object_from_arrays
from formclosure_ros.ros.parameters import NodeSettings

LIMIT = NodeSettings().max_pieces


def separate_triangles(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` one-triangle pieces, none touching another."""
    i = np.arange(n)
    corners = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    at = 3.0 * np.stack([i % 100, (i // 100) % 100, i // 10_000], axis=1)
    return (corners[None] + at[:, None]).reshape(-1, 3), np.arange(3 * n).reshape(-1, 3)


def boxes(n: int, step: float) -> tuple[np.ndarray, np.ndarray]:
    """``n`` unit boxes in a row, ``step`` apart along x (below 1: overlapping; above: gaps)."""
    box = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    i = np.arange(n)
    V = (box.vertices[None] + np.stack([step * i, 0 * i, 0 * i], axis=1)[:, None]).reshape(-1, 3)
    T = (box.faces[None] + len(box.vertices) * i[:, None, None]).reshape(-1, 3)
    return V, T


def _timed(load) -> tuple[float, str]:
    began = time.perf_counter()
    try:
        obj = load()
        what = obj.report.summary()
    except (InvalidInputError, PlanningStopped) as exc:
        what = f"{type(exc).__name__}: {str(exc)[:90]}"
    return time.perf_counter() - began, what


def refusals(counts, directory: str) -> None:
    for n in counts:
        V, T = separate_triangles(n)
        seconds, what = _timed(lambda: object_from_arrays(V, T, max_pieces=LIMIT))
        print(f"{n:>7} one-triangle pieces, arrays: {seconds:7.3f} s  {what}")
        path = os.path.join(directory, f"pieces{n}.stl")
        trimesh.Trimesh(V, T, process=False).export(path)
        seconds, what = _timed(lambda: load_object(path, max_pieces=LIMIT))
        print(f"{n:>7} one-triangle pieces, STL:    {seconds:7.3f} s  {what}")


def per_piece(counts) -> None:
    for label, step in (("apart (refused after)", 3.0), ("overlapping (union)", 0.5),
                        ("gaps of 1e-5 (closed)", 1.0 + 1e-5)):
        for n in counts:
            V, T = boxes(n, step)
            seconds, what = _timed(lambda: object_from_arrays(V, T, max_pieces=n))
            print(f"{n:>5} boxes {label:<22} {seconds:7.3f} s, {1e3 * seconds / n:5.2f} ms a piece  "
                  f"{what[:60]}")


def cancel_latency(n: int, moments) -> None:
    V, T = boxes(n, 1.0 + 1e-5)
    whole, _ = _timed(lambda: object_from_arrays(V, T))
    print(f"{n} boxes across gaps, whole clean-up {whole:.3f} s")
    for at in moments:
        budget = Budget(600.0)
        timer = threading.Timer(at, budget.cancel.set)
        timer.start()
        try:
            object_from_arrays(V, T, budget=budget)
            print(f"  cancel at {at:.2f} s: the load had finished")
        except PlanningStopped:
            print(f"  cancel at {at:.2f} s: stopped {time.perf_counter() - budget.start - at:.3f} s later")
        finally:
            timer.cancel()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer, smaller cases")
    args = parser.parse_args(argv)
    print(f"max_pieces = {LIMIT}")
    with tempfile.TemporaryDirectory() as directory:
        refusals((10_000,) if args.quick else (10_000, 100_000), directory)
    per_piece((100,) if args.quick else (100, 256, 1000))
    cancel_latency(300, (0.05, 0.3, 0.6) if args.quick else (0.05, 0.2, 0.4, 0.6, 0.8, 1.0))


if __name__ == "__main__":
    main()
