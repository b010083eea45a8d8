"""The docstring examples of the Python modules run and hold."""

import doctest
import importlib
import pkgutil

import pytest

import spikemap

MODULES = sorted(
    name
    for _, name, _ in pkgutil.walk_packages(spikemap.__path__, "spikemap.")
    if not name.startswith("spikemap._core")
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    try:
        module = importlib.import_module(name)
    except ImportError as exc:  # an optional extra (e.g. torch) is missing
        pytest.skip(f"{name}: {exc}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} docstring example(s) failed in {name}"


@pytest.mark.parametrize("name", ["VsaOgm", "Bhm", "Scene"])
def test_compiled_class_docstring_examples(name: str) -> None:
    obj = getattr(spikemap, name)
    assert obj.__doc__, f"{name} has no docstring"
    finder = doctest.DocTestFinder(recurse=False)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = finder.find(obj, name, globs={"spikemap": spikemap})
    examples = sum(len(t.examples) for t in tests)
    assert examples > 0, f"{name}'s docstring has no example"
    for t in tests:
        runner.run(t)
    assert runner.failures == 0
