"""The `_core.pyi` stubs describe the extension exactly: same public names, same
parameters (names, kinds, defaults and their values), for every function and method;
and the defaults the bindings declare are the ones the core owns."""

import ast
import inspect
from pathlib import Path

import pytest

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


def stub_constants():
    """Annotated module-level names (`NAME: int`), except type aliases and dunders."""
    tree = ast.parse(STUB.read_text())
    return {n.target.id for n in tree.body if isinstance(n, ast.AnnAssign) and not n.target.id.startswith("_")}


def stub_defaults(fn: ast.FunctionDef):
    """{parameter: default value} of a stub function (literal defaults only)."""
    a = fn.args
    pos = a.args[len(a.args) - len(a.defaults):]
    pairs = list(zip(pos, a.defaults)) + [(p, d) for p, d in zip(a.kwonlyargs, a.kw_defaults) if d is not None]
    return {p.arg: ast.literal_eval(d) for p, d in pairs}


def native_defaults(obj):
    """{parameter: default} of the extension; pyo3 renders a non-literal default (a
    tuple, say) as `...`, which only the stub can then describe."""
    params = inspect.signature(obj).parameters.values()
    return {p.name: p.default for p in params if p.default is not inspect.Parameter.empty and p.default is not Ellipsis}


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
    assert native == set(funcs) | set(classes) | stub_constants()


def test_function_signatures_match():
    funcs, _ = stub_tree()
    for name, fn in funcs.items():
        assert params_of_stub(fn, False) == params_of_native(getattr(_core, name)), name
        assert stub_defaults(fn).items() >= native_defaults(getattr(_core, name)).items(), name


def test_class_members_match():
    _, classes = stub_tree()
    for cname, members in classes.items():
        cls = getattr(_core, cname)
        native = {n for n in dir(cls) if not n.startswith("_")}
        assert native == {m for m in members if not m.startswith("_")}, cname
        for mname, fn in members.items():
            if mname == "__init__":
                assert params_of_stub(fn, True) == params_of_native(cls), cname
                assert stub_defaults(fn).items() >= native_defaults(cls).items(), cname
                continue
            if any(isinstance(d, ast.Name) and d.id == "property" for d in fn.decorator_list):
                assert isinstance(inspect.getattr_static(cls, mname), type(inspect.getattr_static(_core.Sampler, "kind"))), (cname, mname)
                continue
            assert params_of_stub(fn, True) == params_of_native(getattr(cls, mname)), (cname, mname)
            assert stub_defaults(fn).items() >= native_defaults(getattr(cls, mname)).items(), (cname, mname)


def test_module_constants_match():
    tree = ast.parse(STUB.read_text())
    for n in tree.body:
        if isinstance(n, ast.AnnAssign) and n.target.id in stub_constants():
            assert isinstance(getattr(_core, n.target.id), eval(ast.unparse(n.annotation))), n.target.id


def test_guidance_defaults_are_the_cores():
    """The constructor's defaults, in the extension and in the stub, are the core's
    (`GuidanceConfig::default()`, `SoftConfig::default()`), which are the project's
    (suites/profiles.toml's [guidance] table)."""
    d = _core.Guidance.defaults()
    assert list(d) == list(inspect.signature(_core.Guidance).parameters)
    assert native_defaults(_core.Guidance).items() <= d.items()
    _, classes = stub_tree()
    assert stub_defaults(classes["Guidance"]["__init__"]) == d
    assert (d["eta"], d["eta_schedule"], d["temperature"], d["scores"], d["window"]) == (0.05, "constant", 0.5, "paper", (0.0, 1.0))
    g = _core.Guidance()
    assert (g.eta, g.temperature, g.taxonomy, g.scores, g.thresholds) == (d["eta"], d["temperature"], d["taxonomy"], d["scores"], d["thresholds"])


@pytest.mark.parametrize("kind", ["ddpm", "ddim", "flow_euler"])
def test_sampler_defaults_are_the_cores(kind):
    d = _core.Sampler.defaults(kind)
    ctor = getattr(_core.Sampler, kind)
    assert list(d) == list(inspect.signature(ctor).parameters)
    assert native_defaults(ctor) == d
    _, classes = stub_tree()
    assert stub_defaults(classes["Sampler"][kind]) == d
    assert ctor().n_steps == d.get("num_inference_steps", d.get("steps"))


def test_sampler_defaults_of_an_unknown_kind():
    from prigo_harness import errors

    with pytest.raises(errors.ConfigError, match="flow_euler"):
        _core.Sampler.defaults("euler_maruyama")


def test_package_is_typed():
    assert STUB.with_name("py.typed").exists()
