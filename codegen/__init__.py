"""C code generation of the per-joint controller (``dracon.codegen``).

:func:`generate` turns a design result into C sources (in memory) from the
design's one law Function; :func:`write_files` puts them into an output
directory, all or nothing; :func:`dracon.codegen.check.check` compiles them
and proves them equal to CasADi's evaluation of the same Functions;
:func:`dracon.codegen.run.codegen` is the whole ``dracon codegen`` command
(those two import the simulation, so they are not imported here).
"""

from dracon.codegen.emit import CodegenError, Kernel, kernel
from dracon.codegen.functions import ControllerFunctions, c_prefix, check_identifier, controller_functions
from dracon.codegen.output import check_out_dir, write_files
from dracon.codegen.sources import MANIFEST, Generated, generate

__all__ = ["CodegenError", "Kernel", "kernel", "ControllerFunctions", "c_prefix", "check_identifier",
           "controller_functions", "check_out_dir", "write_files", "MANIFEST", "Generated", "generate"]
