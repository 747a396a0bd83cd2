"""C code generation of the per-joint controller (``dracon.codegen``).

:func:`generate` turns a design result into C sources (in memory) from the
design's one law Function; :func:`write_files` puts them into an output
directory, all or nothing; :mod:`dracon.codegen.check` compiles them and
proves them equal to CasADi's evaluation of the same Functions.
"""

from dracon.codegen.emit import CodegenError, Kernel, kernel
from dracon.codegen.functions import ControllerFunctions, c_prefix, check_identifier, controller_functions
from dracon.codegen.output import check_out_dir, write_files
from dracon.codegen.sources import MANIFEST, Generated, generate

__all__ = ["CodegenError", "Kernel", "kernel", "ControllerFunctions", "c_prefix", "check_identifier",
           "controller_functions", "check_out_dir", "write_files", "MANIFEST", "Generated", "generate"]
