"""Every command the README and docs/*.md show still parses: a `streamer` sub-command (and
sub-sub-command) that exists, flags it accepts with values of the right type and choice, and
`python tools/X.py` tools that import and accept their documented options. Cheap (no command is
run); it catches docs drifting from the code the day the code changes."""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import re
import shlex
import sys
from pathlib import Path

import pytest

from streamer.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
#: a command's first words: what a reader types (the venv prefix and `time` are not the command)
_LEAD = re.compile(r"^(?:time\s+)?(?:\.venv/bin/)?(?=streamer\s|python\s+tools/)")
_INLINE = re.compile(r"`((?:time\s+)?(?:streamer [a-z]|python tools/)[^`]*)`")
#: placeholders of a schematic command (`streamer label … --timeline t.png`): check names only
_PLACEHOLDER = ("…", "...")


def doc_commands() -> list[tuple[str, str, bool]]:
    """(where, command, full) for every command in the docs; ``full`` = a fenced ``bash`` line
    (parsed completely), otherwise a command named in prose or a table (names checked)."""
    out = []
    for f in DOCS:
        lines = f.read_text(encoding="utf-8").splitlines()
        fence, pending = None, ""
        for n, line in enumerate(lines, 1):
            m = re.match(r"\s*```(\w*)", line)
            if m:
                fence = None if fence is not None else m.group(1)
                continue
            where = f"{f.relative_to(REPO)}:{n}"
            if fence == "bash":
                text = pending + line.strip()
                if text.endswith("\\"):
                    pending = text[:-1] + " "
                    continue
                pending = ""
                for part in re.split(r"\s*&&\s*", _strip_comment(text)):
                    part = _LEAD.sub("", part.strip())
                    if part.startswith(("streamer ", "python tools/")):
                        out.append((where, part, True))
            elif fence is None:
                for c in _INLINE.findall(line):
                    out.append((where, _LEAD.sub("", c.split(" | ")[0].strip()), False))
    return out


def _strip_comment(text: str) -> str:
    lex = shlex.shlex(text, posix=True, punctuation_chars=False)
    lex.whitespace_split, lex.commenters = True, "#"
    return " ".join(shlex.quote(t) if t != "&&" else t for t in lex)


def _variants(tokens: list[str]) -> list[list[str]]:
    """`--dataset msr|hdm05|utkinect`, `import-clips msr|utkinect …`: one command per choice."""
    for i, t in enumerate(tokens):
        if "|" in t and not t.startswith("-"):
            return [v for c in t.split("|") for v in _variants(tokens[:i] + [c] + tokens[i + 1:])]
    return [tokens]


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> str:
    """'' if ``parser`` accepts ``argv``, else argparse's complaint."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            parser.parse_args(argv)
        except SystemExit as e:
            return err.getvalue().strip().splitlines()[-1] if e.code else ""
    return ""


def _options(parser: argparse.ArgumentParser) -> tuple[set[str], dict[str, argparse.ArgumentParser]]:
    opts = set(parser._option_string_actions)
    subs = next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})
    return opts, subs


def _check_names(parser: argparse.ArgumentParser, tokens: list[str]) -> list[str]:
    """Sub-commands and option names only (a schematic or a fragment of a command line)."""
    opts, subs = _options(parser)
    problems = []
    if subs:
        if not tokens or tokens[0] not in subs:
            return [f"no sub-command {tokens[0] if tokens else ''!r} (has {', '.join(subs)})"]
        opts, subsubs = _options(subs[tokens[0]])
        if subsubs and len(tokens) > 1 and not tokens[1].startswith("-") and tokens[1] not in _PLACEHOLDER:
            if tokens[1] not in subsubs:
                return [f"{tokens[0]}: no sub-command {tokens[1]!r} (has {', '.join(subsubs)})"]
            opts, _ = _options(subsubs[tokens[1]])
    return problems + [f"unknown option {t.split('=')[0]}" for t in tokens
                       if t.startswith("-") and t.split("=")[0] not in opts]


class _Parsed(Exception):
    pass


def tool_parser(script: str) -> argparse.ArgumentParser:
    """The argparse parser a tool's ``main()`` builds (the tool is imported, not run: its
    ``parse_args`` is stopped before it does anything)."""
    path = REPO / script
    assert path.is_file(), f"{script} does not exist"
    name = f"_doc_tool_{path.stem}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            del sys.modules[name]
            raise
    mod = sys.modules[name]
    seen = []

    def stop(self, *a, **k):
        seen.append(self)
        raise _Parsed

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(argparse.ArgumentParser, "parse_args", stop)
        mp.setattr(sys, "argv", [str(path)])
        with pytest.raises(_Parsed):
            mod.main()
    return seen[0]


COMMANDS = doc_commands()


def test_the_docs_show_commands():
    """The extractor finds what is there (a broken regex would make every other test vacuous)."""
    cmds = [c for _, c, _ in COMMANDS]
    assert len(COMMANDS) > 80
    assert any(c.startswith("streamer demo") for c in cmds) and any(c.startswith("python tools/") for c in cmds)
    assert any(c.startswith("streamer calibrate --videos") and c.endswith("--out configs/calibration.toml")
               for c in cmds)                                                              # a continued line


def test_the_calibrate_commands_name_the_board_streamer_markers_prints():
    """A reader prints the sheet, then copies the calibrate line: its board must be the sheet's."""
    d = build_parser(["markers"]).parse_args(["markers", "--out", "x.pdf"])
    board = {"--columns": d.board_columns, "--rows": d.board_rows, "--square-m": d.board_square_m,
             "--marker-m": d.board_marker_m}
    checked = 0
    for where, c, _ in COMMANDS:
        if c.startswith("streamer calibrate") and "--out configs/calibration.toml" in c:
            toks = shlex.split(c)
            got = {k: float(toks[toks.index(k) + 1]) for k in board if k in toks}
            assert got == {k: float(v) for k, v in board.items()}, f"{where}: `{c}`"
            checked += 1
    assert checked >= 3


def _header_calibrate_commands(path: Path) -> list[str]:
    """The ``streamer calibrate … --board …`` commands in a config's leading comment block."""
    head = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        head.append(line.lstrip("#").strip())
    text = "\n".join(head).replace("\\\n", " ")
    cmds = []
    for line in text.splitlines():
        if "streamer calibrate" in line and "--board" in line:
            toks = shlex.split(line[line.index("streamer calibrate"):])
            cmds.append(" ".join(t for t in toks[:next((i for i, t in enumerate(toks) if t.startswith("(")),
                                                        len(toks))]))
    return cmds


def test_config_headers_calibrate_with_the_board_streamer_markers_prints(capsys, tmp_path):
    """live-webcams.toml's header said --square-m 0.04 --marker-m 0.03 for the 35 / 26 mm board the
    sheet carries (a rig scaled by 14 %), and --videos where the guide records a take with
    record-webcams.toml. The headers, the markers hint and plan's remedy must agree with both."""
    from streamer.cli import main
    from streamer.config import CALIBRATION_TAKE, calibration_remedy, load_pipeline

    d = build_parser(["markers"]).parse_args(["markers", "--out", "x.pdf"])
    board = {"--columns": d.board_columns, "--rows": d.board_rows, "--square-m": d.board_square_m,
             "--marker-m": d.board_marker_m}
    rec = next(n for n in load_pipeline(REPO / "configs" / "record-webcams.toml").nodes if n.kind == "recorder")
    assert (REPO / "configs" / rec.params["path"]).resolve() == (REPO / CALIBRATION_TAKE).resolve()
    assert main(["markers", "--out", str(tmp_path / "s.pdf")]) == 0
    hint = capsys.readouterr().out.split("calibrate with: ")[1]
    found = [(f"{c.name} header", cmd) for c in sorted((REPO / "configs").rglob("*.toml"))
             for cmd in _header_calibrate_commands(c)]
    found += [("streamer markers", hint[hint.index("streamer calibrate"):].split(" (")[0]),
              ("plan remedy", calibration_remedy("configs/calibration.toml").split("`")[3])]
    assert len(found) >= 4 and {"live-webcams.toml header", "record-webcams.toml header"} <= {w for w, _ in found}
    for where, c in found:
        toks = shlex.split(c)
        got = {k: float(toks[toks.index(k) + 1]) for k in board if k in toks}
        assert got == {k: float(v) for k, v in board.items()}, f"{where}: `{c}`"
        assert toks[toks.index("--recording") + 1] == CALIBRATION_TAKE, f"{where}: `{c}`"


def test_a_wrong_flag_is_caught():
    """The checks can fail: a flag, a choice and a sub-command the CLI lacks."""
    assert _parse(build_parser(["train"]), ["train", "--clips", "d", "--out", "m.npz", "--no-such"])
    assert _parse(build_parser(["calibrate"]), ["calibrate", "--videos", "a", "--board", "hexagon", "--out", "x"])
    assert _check_names(build_parser(), ["behaviours", "mien"])
    assert _check_names(build_parser(), ["trian", "--clips"])


@pytest.mark.parametrize("where,command,full", COMMANDS, ids=[f"{w} {c[:50]}" for w, c, _ in COMMANDS])
def test_documented_command_parses(where, command, full):
    tokens = shlex.split(command)
    if tokens[0] == "streamer":
        argvs, parser_of = _variants(tokens[1:]), build_parser
    else:
        parser = tool_parser(tokens[1])
        argvs, parser_of = _variants(tokens[2:]), lambda argv: parser
    for argv in argvs:
        if full and not any(p in t for t in argv for p in _PLACEHOLDER):
            problem = _parse(parser_of(argv), argv)
        else:
            problem = "; ".join(_check_names(parser_of(argv), argv))
        assert not problem, f"{where}: `{command}`: {problem}"


def readme_option_claims(text: str) -> list[tuple[str, set[str], set[str]]]:
    """(clause, commands, options) of every README prose clause (a sentence split at '; ';
    tables and fenced blocks left out) naming bare `--option`s, with the `streamer X` commands it
    names or, naming none, those of the sentence's clause before it."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    out = []
    for para in re.split(r"\n\s*\n", text):
        para = " ".join(line for line in para.splitlines() if not line.lstrip().startswith("|"))
        for sentence in re.split(r"\.\s", " ".join(para.split())):
            cmds: set[str] = set()
            for clause in sentence.split("; "):
                cmds = set(re.findall(r"`streamer ([a-z][a-z-]*)", clause)) or cmds
                opts = set(re.findall(r"`(--[a-z][a-z-]*)", clause))
                if cmds and opts:
                    out.append((clause, cmds, opts))
    return out


def test_readme_options_belong_to_the_commands_named_beside_them():
    """The README said `import-clips …` with `--subjects`/`--split` pick the subject splits;
    those are train / evaluate options. An option named in prose is one of the clause's commands'."""
    def known(cmds):                          # (a command that does not exist: test_documented_command_parses)
        subs = [_options(build_parser([c]))[1].get(c) for c in cmds]
        return set().union(*(set(p._option_string_actions) for p in subs if p is not None))

    claims = readme_option_claims((REPO / "README.md").read_text(encoding="utf-8"))
    assert claims
    for clause, cmds, opts in claims:
        assert opts <= known(cmds), f"README: {sorted(opts - known(cmds))} are not options of {sorted(cmds)}: {clause}"
    old = ("`streamer import-clips msr|utkinect|amc|bvh|kinect-csv SRC… OUT` converts skeletons; "
           "`--subjects`/`--split configs/splits/….toml` pick the standard subject splits.")
    ((_, cmds, opts),) = [c for c in readme_option_claims(old) if c[2]]
    assert cmds == {"import-clips"} and not opts <= known(cmds)       # the check can fail
