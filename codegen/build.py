"""The generated files in a scratch directory, compiled with given flags."""

from __future__ import annotations

from pathlib import Path

from dracon.codegen import harness as hz
from dracon.codegen.emit import CodegenError
from dracon.codegen.report import Check
from dracon.codegen.toolchain import compile_c

__all__ = ["Build", "compile_check"]


class Build:
    """The generated files in a scratch directory, and what was compiled there."""

    def __init__(self, design_result, generated, root):
        self.dr, self.gen, self.root = design_result, generated, Path(root)
        for name, text in generated.files.items():
            (self.root / name).write_text(text)
        (self.root / "harness.c").write_text(hz.harness_source(generated.prefix, generated.n))
        p = generated.prefix
        self.joints = [f"{p}_j{k}.c" for k in range(1, generated.n + 1)]
        self.controller = [*self.joints, f"{p}_arm.c"]
        self.plant = [f"{p}_plant.c"]
        self._objects, self._programs = {}, {}

    def objects(self, cc, flags, tag):
        """Compile every controller and plant source (once per tag); return {source: object path}."""
        key = (cc, tuple(flags), tag)
        if key not in self._objects:
            self._objects[key] = {src: compile_c(cc, flags, [src], f"{tag}_{src[:-2]}.o", cwd=self.root,
                                                 cache=True)
                                  for src in self.controller + self.plant}
        return self._objects[key]

    def program(self, cc, flags, tag, main="harness.c"):
        """Compile ``main`` and link it with the objects of ``tag`` (once); return the executable's path."""
        key = (cc, tuple(flags), tag, main)
        if key not in self._programs:  # the armhf check links the gcc harness the host checks built
            objs = self.objects(cc, flags, tag)
            mo = compile_c(cc, flags, [main], f"{tag}_{main[:-2]}.o", cwd=self.root, cache=True)
            self._programs[key] = compile_c(cc, flags, [mo.name, *(o.name for o in objs.values())],
                                            f"{tag}_{main[:-2]}", cwd=self.root, link=True, cache=True)
        return self._programs[key]


def compile_check(b, cc, flags, tag, name):
    """A Check for compiling every file (controller, plant, harness, example) with ``flags``."""
    try:
        exe = b.program(cc, flags, tag)
        b.program(cc, flags, tag, main="main.c")
    except CodegenError as exc:
        return Check(name, False, str(exc)), None
    return Check(name, True, f"{cc} {' '.join(flags)}: no diagnostics"), exe
