"""What the benchmark scripts share: writing a result file."""

from __future__ import annotations

import json
from pathlib import Path


def write_result(result, out):
    """Write ``result`` as indented JSON to ``out`` (its folder made if needed)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=str))
    print(f"wrote {out}")
