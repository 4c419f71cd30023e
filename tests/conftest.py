import functools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import pytest

import flextopp as ft


@functools.lru_cache(maxsize=None)
def case(name: str):
    return ft.load_case(name)


@functools.lru_cache(maxsize=None)
def planned(name: str, method: str, grid: int = 150):
    c = case(name)
    return ft.plan(c.robot, c.path, c.bounds, method, options=ft.PlanOptions(grid=grid))


@pytest.fixture
def get_case():
    return case


@pytest.fixture
def get_plan():
    return planned


@pytest.fixture
def qb():
    return case("qb-2dof")


@pytest.fixture
def qb_vertical():
    return case("qb-2dof-vertical")
