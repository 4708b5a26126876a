"""One source per parameter default: the C++ option structs (cfg/parameters.py says which field).

Fails when a README parameter table (default or run-time column) disagrees with the structs, when
the dynamic_reconfigure .cfg files tune other parameters or generate other defaults, when a
nodelet writes a default literal into param(), or when a launch file sets a parameter the user
did not give.
"""
import glob
import importlib.util
import os
import re
import xml.etree.ElementTree as ET

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _load_parameters():
    spec = importlib.util.spec_from_file_location("tp_cfg_parameters",
                                                  os.path.join(ROOT, "cfg", "parameters.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


P = _load_parameters()
SECTIONS = {"pair_fusion": "### transfusion_pose/PairFusionNodelet",
            "triangulation": "### transfusion_pose/TriangulationNodelet"}
CFG = {"pair_fusion": "PairFusion", "triangulation": "Triangulation"}
# Launch arguments that are the launch file's own choice, not a copy of a struct default.
LAUNCH_CHOICES = {
    ("transfusion_pose.launch", "localiser"): "the shipped localiser model (a path only $(find) knows)",
    ("replay.launch", "localiser"): "passed through to transfusion_pose.launch",
    ("pair_host.launch", "image_transport"): "a pair host reads compressed images (README)",
}


def readme_rows(nodelet):
    """{parameter: (default cell, run-time cell)} of the nodelet's README parameter table."""
    with open(os.path.join(ROOT, "README.md")) as f:
        text = f.read()
    start = text.index(SECTIONS[nodelet])
    end = text.find("\n### ", start + 1)
    section = text[start:end if end > 0 else len(text)]
    lines = section.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("| parameter |"))
    columns = [c.strip() for c in lines[header].strip("|").split("|")]
    assert columns[:3] == ["parameter", "default", "run time"], columns
    rows = {}
    for line in lines[header + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        name = re.match(r"`~([^`]+)`", cells[0]).group(1)
        rows[name] = (cells[1], cells[2])
    return rows


def same_default(cell, value):
    cell = cell.strip("`")
    if isinstance(value, bool) or isinstance(value, str):
        return cell == P.readme_text(value)
    try:
        return float(cell) == float(value)
    except ValueError:
        return False


@pytest.mark.parametrize("nodelet", sorted(SECTIONS))
def test_readme_table_matches_the_structs(nodelet):
    rows = readme_rows(nodelet)
    names = [p.name for p in P.NODELETS[nodelet]]
    assert sorted(rows) == sorted(names), "README rows vs cfg/parameters.py"
    for p in P.NODELETS[nodelet]:
        cell, run_time = rows[p.name]
        if p.doc is not None:
            assert cell == p.doc, p.name
        else:
            value = P.default(nodelet, p.name)
            assert same_default(cell, value), (
                f"README ~{p.name}: default {cell!r}, {p.header} {p.struct}::{p.field} = {value!r}")
        assert run_time == ("yes" if p.tunable else ""), f"README ~{p.name}: run time {run_time!r}"


def test_struct_reader_reads_declarator_lists_and_enums(tmp_path):
    header = tmp_path / "h.h"
    header.write_text("struct Other { int x = 9; };\n"
                      "struct S {\n  enum class ViewRule { kOfficial, kWeighted };\n"
                      "  ViewRule rule = ViewRule::kOfficial;  // a comment, with = and ,\n"
                      "  bool a = false, b = true;\n  std::string s, t = \"x\";\n"
                      "  double d = 1e-3;  /* x = 2; */\n  int f() const { return 1; }\n"
                      "  int n = 4;\n};\n")
    read = lambda field: P.field_default(str(header), "S", field)  # noqa: E731
    assert read("rule") == "official"
    assert (read("a"), read("b"), read("s"), read("t")) == (False, True, "", "x")
    assert (read("d"), read("n")) == (1e-3, 4)
    with pytest.raises(KeyError):
        read("x")


@pytest.mark.parametrize("nodelet", sorted(SECTIONS))
def test_cfg_generates_the_struct_defaults(nodelet):
    generated = pytest.importorskip(f"transfusion_pose.cfg.{CFG[nodelet]}Config")
    tunable = {p.name: P.default(nodelet, p.name) for p in P.tunable(nodelet)}
    assert generated.defaults == tunable
    with open(os.path.join(ROOT, "cfg", CFG[nodelet] + ".cfg")) as f:
        source = f.read()
    # The .cfg writes ranges only: no default next to any tunable name.
    assert "gen.add(" not in source


def _calls(text, function):
    """The argument lists (top-level split) of every call of `function` in C++ source text."""
    for m in re.finditer(r"\b" + function + r"\s*(<[^>()]*>)?\s*\(", text):
        depth, i = 1, m.end()
        while depth:
            depth += {"(": 1, ")": -1}.get(text[i], 0)
            i += 1
        yield P._split(text[m.end():i - 1], ",")


LITERAL = re.compile(r'^(true|false|nullptr|[-+]?\d[\w.+-]*|"[^"]*"|\'.\')$')


def nodelet_sources():
    return sorted(glob.glob(os.path.join(ROOT, "src", "nodelets", "*.h")) +
                  glob.glob(os.path.join(ROOT, "src", "nodelets", "*.cpp")))


def test_no_default_literal_in_param_calls():
    offenders = []
    for path in nodelet_sources():
        with open(path) as f:
            text = P._strip_comments(f.read())
        for args in _calls(text, "param"):
            default = args[2] if len(args) == 3 else args[1] if len(args) == 2 else ""
            if LITERAL.match(default.strip()):
                offenders.append(f"{os.path.basename(path)}: param({', '.join(args)})")
    assert offenders == []


def test_every_parameter_read_is_in_the_table():
    known = {p.name for ps in P.NODELETS.values() for p in ps}
    read = set()
    for path in nodelet_sources():
        with open(path) as f:
            text = P._strip_comments(f.read())
        for function in ("param", "getParam"):
            for args in _calls(text, function):
                m = re.fullmatch(r'"(\w+)"', args[0].strip()) if args else None
                if m:
                    read.add(m.group(1))
    assert "threads" in read and "view_rule" in read  # the scan sees the parameter readers
    assert read - known == set()


def test_launch_files_pass_only_what_the_user_gives():
    struct_defaults = {p.name for ps in P.NODELETS.values() for p in ps if p.header is not None}
    problems = []
    for path in sorted(glob.glob(os.path.join(ROOT, "launch", "*.launch"))):
        name = os.path.basename(path)
        root = ET.parse(path).getroot()
        for arg in root.iter("arg"):
            if arg.get("name") in struct_defaults and arg.get("default") is not None:
                if (name, arg.get("name")) not in LAUNCH_CHOICES and arg.get("default") != " ":
                    problems.append(f"{name}: arg {arg.get('name')} default {arg.get('default')!r}")
        for node in root.iter("node"):
            if "Nodelet" not in (node.get("args") or ""):
                continue
            for param in node.iter("param"):
                if (param.get("name") in struct_defaults and param.get("if") is None
                        and (name, param.get("name")) not in LAUNCH_CHOICES):
                    problems.append(f"{name}: param {param.get('name')} set unconditionally")
    assert problems == []
