"""Fixtures for the library tests: rendered simulator drives, cached between runs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from groundgazer.bench import dataset_for


@pytest.fixture(scope="session")
def rendered_drive(request: pytest.FixtureRequest, tmp_path_factory) -> Callable[..., Path]:
    """``rendered_drive(preset, frames=, seed=) -> Path``: a ``groundgazer simulate`` folder.

    Rendered by ``groundgazer.bench.dataset_for``, so keyed as ``groundgazer bench``
    keys its cache (preset, frames, seed and a hash of the simulator's source): a
    changed renderer never reuses stale frames.  Kept in pytest's cache dir
    (``.pytest_cache/d/groundgazer-drives``) across runs; where the cache is off
    (``-p no:cacheprovider``, as ``.ci/run`` runs) rendered afresh into a temp dir.
    """
    cache = getattr(request.config, "cache", None)
    cache_dir = (
        cache.mkdir("groundgazer-drives")
        if cache is not None
        else tmp_path_factory.mktemp("groundgazer-drives")
    )

    def render(preset: str, *, frames: int, seed: int) -> Path:
        return dataset_for(preset, frames=frames, seed=seed, cache_dir=cache_dir, progress=False)

    return render
