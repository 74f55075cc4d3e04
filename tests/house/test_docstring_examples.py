"""The Examples in the package's docstrings run and print what they say."""

import doctest
import importlib
import pkgutil

import pytest

import vaisdc_mj
import vaisdc_mj.controllers


def _modules():
    # walk_packages misses vaisdc_mj.controllers in an editable install (its own folder).
    for pkg in (vaisdc_mj, vaisdc_mj.controllers):
        yield pkg.__name__
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg.__name__ + "."):
            if not info.name.endswith("__main__"):
                yield info.name


@pytest.mark.parametrize("name", sorted(set(_modules())))
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
