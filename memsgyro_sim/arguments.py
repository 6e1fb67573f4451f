"""Checks of the Python API's scalar arguments, so that a wrong one is an error naming it.

Python would take a string or a bool where a number is meant (float('1000') is 1000.0,
True is 1, 'no' is true), and a NaN passes every comparison it fails; these turn each of
those into a TypeError or ValueError that names the argument and its unit.
"""

import math
import numbers

import numpy as np

__all__ = ['finite_number', 'flag']


def finite_number(name: str, value, unit: str) -> float:
    """`value` as a float if it is a finite real number (not a bool or a string)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f'{name} must be a number [{unit}], got {value!r}')
    if not math.isfinite(value):
        raise ValueError(f'{name} must be a finite number [{unit}], got {value!r}')
    return float(value)


def flag(name: str, value) -> bool:
    """`value` if it is a bool (numpy's too)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f'{name} must be True or False, got {value!r}')
    return bool(value)
