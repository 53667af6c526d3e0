"""unzipfmu.py FMU DEST_DIR: extracts an FMU (no unzip binary needed on CI)."""
import sys
import zipfile

with zipfile.ZipFile(sys.argv[1]) as zf:
    zf.extractall(sys.argv[2])
