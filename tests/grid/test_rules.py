"""Rules files: the shipped default, the syntax, every error message, the table cache on disk."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.errors import ConfigError
from aigtool.grid import fuzzy
from aigtool.rules import DEFAULT_RULES_PATH, cache_dir, gain_table, load_rules

DEFAULT_TEXT = DEFAULT_RULES_PATH.read_text(encoding="utf-8")
QUALITIES = (0.8, 0.5, 0.95, 0.7)


def test_default_rules_ship_inside_the_package() -> None:
    assert DEFAULT_RULES_PATH.name == "default.rules"
    assert DEFAULT_RULES_PATH.parent == Path(fuzzy.__file__).resolve().parents[1] / "rules"


def test_load_rules_none_and_empty_mean_the_default() -> None:
    a, b, c = load_rules(None), load_rules(""), load_rules(DEFAULT_RULES_PATH)
    assert a.sha256 == b.sha256 == c.sha256
    assert a.sha256 == hashlib.sha256(DEFAULT_TEXT.encode("utf-8")).hexdigest()


def test_default_rules_declare_every_stage_variable() -> None:
    rules = load_rules(None)
    assert set(rules.variables) == set(fuzzy.INPUTS) | set(fuzzy.OUTPUTS)
    assert rules.stage_rules("k_cred") and rules.stage_rules("k_in")
    # the paper's example rule about outdated, often measured cells is in the file
    assert any(r.output == "k_in" and r.term == "very_high" and
               {v for v, _ in fuzzy.cond_vars(r.cond)} == {"age", "count"}
               for r in rules.rules)


def test_syntax_is_case_insensitive_and_allows_comments() -> None:
    text = DEFAULT_TEXT.replace("IF count IS few THEN k_cred IS low",
                                "if count is few then k_cred is low   # lower case works")
    rules = fuzzy.parse_rules(text, "x.rules")
    assert len(rules.rules) == len(load_rules(None).rules)


def test_parenthesised_or_and_not_parse() -> None:
    rules = load_rules(None)
    conds = [r.cond for r in rules.rules]
    assert any(c[0] == "and" and c[2][0] == "or" for c in conds)
    assert any(c[0] == "and" and c[1][0] == "not" for c in conds)


def _replace_line(text: str, startswith: str, new: str) -> tuple[str, int]:
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(startswith):
            lines[i] = new
            return "\n".join(lines) + "\n", i + 1
    raise AssertionError(f"no line starts with {startswith!r}")


@pytest.mark.parametrize(("old", "new", "message"), [
    ("IF count IS few THEN k_cred IS low", "IF count IS few THEN k_cred IS lowish",
     "unknown term 'lowish' of 'k_cred'"),
    ("IF count IS few THEN k_cred IS low", "IF count IS plenty THEN k_cred IS low",
     "unknown term 'plenty' of 'count'"),
    ("IF count IS few THEN k_cred IS low", "IF speed IS few THEN k_cred IS low",
     "unknown variable 'speed'"),
    ("IF count IS few THEN k_cred IS low", "IF count IS few k_cred IS low",
     "expected 'THEN', got 'k_cred'"),
    ("IF count IS few THEN k_cred IS low", "IF count IS few THEN k_cred IS",
     "rule ends early: expected a term name"),
    ("IF count IS few THEN k_cred IS low", "IF (count IS few THEN k_cred IS low",
     "expected '\\)', got 'THEN'"),
    ("IF count IS few THEN k_cred IS low", "IF count IS few THEN k_cred IS low WEIGHT 2",
     "WEIGHT must be in \\[0, 1\\], got 2"),
    ("IF count IS few THEN k_cred IS low", "IF count IS few THEN k_cred IS low extra",
     "unexpected 'extra' after the consequent"),
    ("IF count IS few THEN k_cred IS low", "IF age IS new THEN k_cred IS low",
     "a rule for 'k_cred' cannot use 'age'"),
    ("IF count IS few THEN k_cred IS low", "IF count IS few THEN quality IS low",
     "THEN 'quality': not an output"),
    ("IF count IS few THEN k_cred IS low", "WHEN count IS few THEN k_cred IS low",
     "expected INPUT, OUTPUT, TERM or IF, got 'WHEN'"),
    ("TERM few ", "TERM few      trimf  0 5 1", "trimf needs a <= b <= c"),
    ("TERM few ", "TERM few      trimf  0 1", "trimf takes 3 parameters, got 2"),
    ("TERM few ", "TERM few      bellmf 0 1 2", "unknown membership function 'bellmf'"),
    ("TERM few ", "TERM few      trimf  0 x 5", "trimf parameter: expected a number, got 'x'"),
    ("TERM few ", "TERM few      trimf  20 30 40", "is zero everywhere on the universe"),
    ("TERM new ", "TERM new      gaussmf 0 0", "needs sigma > 0"),
    ("INPUT count", "INPUT count RANGE 0 10 STEP 3", "STEP 3 does not divide RANGE 0 10"),
    ("INPUT count", "INPUT count RANGE 10 0 STEP 1", "RANGE needs lo < hi"),
    ("INPUT count", "INPUT count 0 10 1", "expected '<INPUT\\|OUTPUT> name RANGE lo hi STEP"),
    ("INPUT count", "INPUT amount RANGE 0 10 STEP 1", "unknown input variable 'amount'"),
    ("INPUT count", "INPUT quality RANGE 0 10 STEP 1", "variable 'quality' declared twice"),
])
def test_bad_rules_name_file_line_and_problem(old: str, new: str, message: str) -> None:
    text, line = _replace_line(DEFAULT_TEXT, old, new)
    with pytest.raises(ConfigError, match=rf"^bad\.rules:{line}: .*{message}"):
        fuzzy.parse_rules(text, "bad.rules")


def test_missing_variable_is_reported_at_end_of_file() -> None:
    lines = DEFAULT_TEXT.splitlines()
    start = next(i for i, s in enumerate(lines) if s.startswith("INPUT age"))
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].startswith("TERM"))
    kept = lines[:start] + lines[end:]
    kept = [s for s in kept if "age IS" not in s]
    with pytest.raises(ConfigError, match=rf"^r:{len(kept)}: end of file: INPUT 'age' is not "
                                          r"declared"):
        fuzzy.parse_rules("\n".join(kept), "r")


def test_missing_stage_rules_are_reported() -> None:
    kept = [s for s in DEFAULT_TEXT.splitlines() if "THEN k_in" not in s]
    with pytest.raises(ConfigError, match=r"end of file: no rule gives 'k_in'"):
        fuzzy.parse_rules("\n".join(kept), "r")


def test_term_before_variable_is_reported() -> None:
    with pytest.raises(ConfigError, match=r"^r:2: TERM before any INPUT or OUTPUT"):
        fuzzy.parse_rules("# x\nTERM low trimf 0 0 1\n", "r")


def test_load_rules_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.rules:0: no such rules file"):
        load_rules(tmp_path / "nope.rules")
    bad = tmp_path / "latin1.rules"
    bad.write_bytes(b"# ok\n# caf\xe9\n")
    with pytest.raises(ConfigError, match=r"latin1\.rules:2: not UTF-8 text"):
        load_rules(bad)
    with pytest.raises(ConfigError, match=r"is a directory"):
        load_rules(tmp_path)


def test_replacing_rules_changes_the_hash(tmp_path: Path) -> None:
    p = tmp_path / "mine.rules"
    p.write_text(DEFAULT_TEXT + "\n# my change\n", encoding="utf-8")
    mine = load_rules(p)
    assert mine.source == str(p)
    assert mine.sha256 != load_rules(None).sha256


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("IFTHENISANDORNOTk_credcount()#. 0123456789\n"
                                              "INPUTOUTPUTRANGESTEPTERMtrimf")), max_size=300))
def test_any_text_gives_a_rule_set_or_a_config_error(text: str) -> None:
    try:
        fuzzy.parse_rules(text, "fuzz.rules")
    except ConfigError as exc:
        assert re.match(r"^fuzz\.rules:\d+: ", str(exc))


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=0, max_value=len(DEFAULT_TEXT) - 1),
       st.text(min_size=1, max_size=8))
def test_mutated_default_rules_give_a_rule_set_or_a_config_error(pos: int, junk: str) -> None:
    try:
        fuzzy.parse_rules(DEFAULT_TEXT[:pos] + junk + DEFAULT_TEXT[pos + 1:], "m.rules")
    except ConfigError as exc:
        assert re.match(r"^m\.rules:\d+: ", str(exc))


# ---------------------------------------------------------------- disk cache


@pytest.fixture()
def fresh_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    fuzzy.forget_tables()
    yield tmp_path / "aigtool"
    fuzzy.forget_tables()


def test_disk_cache_is_written_and_read_back(fresh_cache: Path) -> None:
    rules = load_rules(None)
    assert cache_dir() == fresh_cache
    first = gain_table(rules, QUALITIES)
    files = list(fresh_cache.glob("gains-*.bin"))
    assert len(files) == 1
    assert files[0].read_bytes() == first.to_bytes()
    fuzzy.forget_tables()
    again = gain_table(rules, QUALITIES)
    assert again is not first
    assert again.to_bytes() == first.to_bytes()


def test_corrupt_cache_file_is_ignored_and_rebuilt(fresh_cache: Path) -> None:
    rules = load_rules(None)
    good = gain_table(rules, QUALITIES).to_bytes()
    (path,) = fresh_cache.glob("gains-*.bin")
    for broken in (b"", b"garbage\n", good[:-8], good[:200] + b"\xff" * 16 + good[216:]):
        path.write_bytes(broken)
        fuzzy.forget_tables()
        assert gain_table(rules, QUALITIES).to_bytes() == good
        assert path.read_bytes() == good


def test_unusable_cache_dir_does_not_stop_compiling(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    fuzzy.forget_tables()
    table = gain_table(load_rules(None), QUALITIES)
    assert table.rules_sha256 == load_rules(None).sha256
    fuzzy.forget_tables()
