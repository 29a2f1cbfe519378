"""Export of reduced models: files (save/load, no pickles) and C code generation."""

from .codegen import check_c, export_c
from .files import load_rom, save_rom

__all__ = ["save_rom", "load_rom", "export_c", "check_c"]
