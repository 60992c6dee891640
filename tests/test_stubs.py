"""The `_core.pyi` stubs describe the extension exactly: same public names, same
parameters (names, kinds, defaults present or not), for every function and method."""

import ast
import inspect
from pathlib import Path

import prigo_harness
from prigo_harness import _core

STUB = Path(prigo_harness.__file__).with_name("_core.pyi")


def stub_tree():
    tree = ast.parse(STUB.read_text())
    funcs, classes = {}, {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            funcs[node.name] = node
        elif isinstance(node, ast.ClassDef):
            classes[node.name] = {n.name: n for n in node.body if isinstance(n, ast.FunctionDef)}
    return funcs, classes


def params_of_stub(fn: ast.FunctionDef, drop_self: bool):
    a = fn.args
    pos = [p.arg for p in a.args]
    if drop_self and pos and pos[0] in ("self",):
        pos = pos[1:]
    n_def = len(a.defaults)
    out = [(p, "pos", i >= len(pos) - n_def) for i, p in enumerate(pos)]
    out += [(p.arg, "kw", d is not None) for p, d in zip(a.kwonlyargs, a.kw_defaults)]
    return out


def params_of_native(obj):
    sig = inspect.signature(obj)
    out = []
    for p in sig.parameters.values():
        if p.name in ("self", "$self", "$type"):
            continue
        kind = "kw" if p.kind is inspect.Parameter.KEYWORD_ONLY else "pos"
        out.append((p.name, kind, p.default is not inspect.Parameter.empty))
    return out


def test_public_names_match():
    funcs, classes = stub_tree()
    native = {n for n in dir(_core) if not n.startswith("_")}
    assert native == set(funcs) | set(classes)


def test_function_signatures_match():
    funcs, _ = stub_tree()
    for name, fn in funcs.items():
        assert params_of_stub(fn, False) == params_of_native(getattr(_core, name)), name


def test_class_members_match():
    _, classes = stub_tree()
    for cname, members in classes.items():
        cls = getattr(_core, cname)
        native = {n for n in dir(cls) if not n.startswith("_")}
        assert native == {m for m in members if not m.startswith("_")}, cname
        for mname, fn in members.items():
            if mname == "__init__":
                assert params_of_stub(fn, True) == params_of_native(cls), cname
                continue
            if any(isinstance(d, ast.Name) and d.id == "property" for d in fn.decorator_list):
                assert isinstance(inspect.getattr_static(cls, mname), type(inspect.getattr_static(_core.Sampler, "kind"))), (cname, mname)
                continue
            assert params_of_stub(fn, True) == params_of_native(getattr(cls, mname)), (cname, mname)


def test_package_is_typed():
    assert STUB.with_name("py.typed").exists()
