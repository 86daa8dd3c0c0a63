"""The generated bad-input corpus (:mod:`thermomap.testing.bad_inputs`): every case refused properly.

Each case runs in this process through ``thermomap.cli.main.main``: exit 2, one line on stderr naming the
file (or option) and what is wrong, nothing under the final output name. Run as a script
(``PYTHONPATH=src python tests/corpus/test_bad_input_corpus.py [ID-PREFIX ...]``) it prints the counts by
class and verb, the failures and the slowest cases.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import pytest

from thermomap.cli.main import main
from thermomap.targets import CheckerboardPattern, PlateTarget, save_target
from thermomap.testing.bad_inputs import Case, build_corpus, counts, run_case


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> list[Case]:
    return build_corpus(tmp_path_factory.mktemp("corpus"))


def test_the_corpus_is_large_and_covers_every_verb(corpus: list[Case]) -> None:
    verbs = {c.verb for c in corpus}
    assert len(corpus) >= 300
    assert verbs >= {
        "map", "inspect", "acquire", "calibrate", "reflections", "intrinsics", "play", "verify", "emissivity",
        "simulate", "demo",
    }  # fmt: skip
    assert len({c.id for c in corpus}) == len(corpus)


def test_every_bad_input_is_refused_with_one_line_and_exit_2(corpus: list[Case]) -> None:
    failures = {c.id: why for c in corpus if (why := run_case(c, main)) is not None}
    assert not failures, "\n".join(f"{cid}: {why}" for cid, why in failures.items())


def test_the_check_catches_a_good_input_and_a_wrong_message(tmp_path: Path) -> None:
    """The corpus's check itself can fail: a command that succeeds, or names another file, is reported."""
    out = tmp_path / "sim"
    ok = Case("ok", "none", ("simulate", "plate", "--out", str(out), "--poses", "0"), ("--poses",), str(out))
    assert run_case(ok, main) is None
    wrong = Case(
        "wrong", "none", ("simulate", "plate", "--out", str(out), "--poses", "0"), ("elsewhere.yml",)
    )
    assert "does not name elsewhere.yml" in str(run_case(wrong, main))
    good = tmp_path / "plate.yml"
    save_target(good, PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08))))
    assert "exit 0" in str(run_case(Case("good", "none", ("inspect", str(good)), (str(good),)), main))


def _report(prefixes: list[str]) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        cases = [c for c in build_corpus(Path(tmp)) if not prefixes or c.id.startswith(tuple(prefixes))]
        failures: dict[str, str] = {}
        took: dict[str, float] = {}
        for case in cases:
            started = time.monotonic()
            why = run_case(case, main)
            took[case.id] = time.monotonic() - started
            if why is not None:
                failures[case.id] = why
    for cid, why in failures.items():
        print(f"FAIL {cid}: {why}")
    print(counts(cases, failures))
    print(f"\n{sum(took.values()):.1f} s; slowest:")
    for cid, seconds in sorted(took.items(), key=lambda kv: -kv[1])[:10]:
        print(f"  {seconds:6.2f} s {cid}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(_report(sys.argv[1:]))
