"""Write urdf/gsp_6ucu.urdf from gspfk.GSPGeometry.paper() (run: python urdf/generate_urdf.py).

tests/test_urdf.py fails when the committed file and the geometry drift apart.
"""

from pathlib import Path

import gspfk
from gspfk.urdf import make_urdf

if __name__ == "__main__":
    path = Path(__file__).with_name("gsp_6ucu.urdf")
    path.write_text(make_urdf(gspfk.GSPGeometry.paper()))
    print(f"wrote {path}")
