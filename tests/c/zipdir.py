"""zipdir.py SRC_DIR OUT.fmu: zips a staged FMU folder (no unzip/zip on CI)."""
import os
import sys
import zipfile

src, out = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
    for base, _dirs, files in sorted(os.walk(src)):
        for name in sorted(files):
            full = os.path.join(base, name)
            zf.write(full, os.path.relpath(full, src).replace(os.sep, "/"))
