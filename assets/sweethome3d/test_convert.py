#!/usr/bin/env python3
"""convert.py on a small hand-made Sweet Home 3D library with known answers.

Run: python3 assets/sweethome3d/test_convert.py (services/tests/third_party_library.rs runs it).
"""

import json
import subprocess
import sys
import tempfile
import unittest
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

CUBE_OBJ = """mtllib cube.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
usemtl wood
f 1 2 3
f 1 3 4
"""
CUBE_MTL = """newmtl wood
Kd 0.5 0.4 0.3
map_Kd -s 1 1 1 wood.png
map_Ka ../../elsewhere/secret.png
"""

CATALOG = r"""# a hand-made catalog
id=Test#Catalog
license=Creative Commons Attribution 3.0 license

id#1=Test#bedside
name#1=Bedside table
tags#1=Blend Swap, Night table, Nightstand, Seat
category#1=Bedroom
model#1=/test/cube/cube.obj
width#1=50
depth#1=40
height#1=45
doorOrWindow#1=false
creator#1=Ann Author

id#2=Test#phone-chair
name#2=Caf\u00e9 \
  chair
category#2=Kitchen
model#2=/test/cube/cube.obj
width#2=40
depth#2=45
height#2=90
modelRotation#2=1 0 0 0 0 1 0 -1 0
doorOrWindow#2=false
creator#2=Bob

id#3=Test#door
name#3=Door
category#3=Doors and windows
model#3=/test/cube/cube.obj
width#3=90
depth#3=10
height#3=210
doorOrWindow#3=true

id#4=Test#pool
name#4=Pool table
category#4=Miscellaneous
model#4=/test/cube/cube.obj
width#4=250
depth#4=140
height#4=80
doorOrWindow#4=false

id#5=Test#lamp
name#5=Lamp
category#5=Lights
model#5=/test/cube/cube.obj
width#5=40
depth#5=40
height#5=50
elevation#5=190
doorOrWindow#5=false

id#6=Test#tilted
name#6=Armchair
category#6=Living room
model#6=/test/cube/cube.obj
width#6=80
depth#6=80
height#6=90
modelRotation#6=0.7071 0 0.7071 0 1 0 -0.7071 0 0.7071
doorOrWindow#6=false

id#7=Test#upper
name#7=Kitchen cabinet
category#7=Kitchen
model#7=/test/cube/cube.obj
width#7=60
depth#7=35
height#7=70
elevation#7=145
doorOrWindow#7=false
"""


class ConvertTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        root = Path(cls.tmp.name)
        furniture = root / "furniture"
        furniture.mkdir()
        with zipfile.ZipFile(furniture / "Test.sh3f", "w") as z:
            z.writestr("PluginFurnitureCatalog.properties", CATALOG.encode("latin-1"))
            z.writestr("LICENSE.TXT", "the test licence")
            z.writestr("test/cube/cube.obj", CUBE_OBJ)
            z.writestr("test/cube/cube.mtl", CUBE_MTL)
            z.writestr("test/cube/wood.png", b"\x89PNG not really")
            z.writestr("test/cube/unused.png", b"not named by the MTL")
        cls.out = root / "library"
        run = subprocess.run(
            [sys.executable, str(HERE / "convert.py"), "--furniture", str(furniture), "--out", str(cls.out)],
            capture_output=True,
            text=True,
        )
        cls.stdout, cls.stderr = run.stdout, run.stderr
        assert run.returncode == 0, run.stderr
        cls.assets = {
            json.loads(p.read_text())["id"]: json.loads(p.read_text()) for p in cls.out.glob("*/asset.json")
        }

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def test_keeps_only_the_furniture_whose_name_reads_as_a_category(self):
        self.assertEqual(sorted(self.assets), ["sh3d-test-bedside", "sh3d-test-lamp", "sh3d-test-phone-chair"])
        self.assertIn("skipped:", self.stdout)
        for reason in ("not indoor furniture", "no category for its name", "model rotation not a quarter-turn"):
            self.assertIn(reason, self.stdout)

    def test_sizes_in_metres_categories_licence_and_synonym_tags(self):
        a = self.assets["sh3d-test-bedside"]
        self.assertEqual(a["category"], "nightstand")
        self.assertEqual(a["retrieval_class"], "cabinet")
        self.assertEqual(a["size_m"], [0.5, 0.4, 0.45])
        self.assertEqual((a["up_axis"], a["front_axis"]), ("+y", "+z"))
        # A catalog the script has no SPDX name for keeps its own licence words.
        self.assertEqual(a["license"], "Creative Commons Attribution 3.0 license")
        self.assertEqual(a["author"], "Ann Author")
        # "Night table" names the category; "Seat" and "Blend Swap" do not, "Nightstand" is its name.
        self.assertEqual(a["aliases"], ["night table"])
        self.assertIn("Test.sh3f, Test#bedside", a["source"])

    def test_model_rotation_gives_the_file_axes_and_escapes_are_read(self):
        a = self.assets["sh3d-test-phone-chair"]
        self.assertEqual(a["caption"], "Café chair")
        self.assertEqual(a["category"], "dining_chair")
        # R·(x, y, z) = (x, z, −y): the file's +z lands on up, its −y on the front.
        self.assertEqual((a["up_axis"], a["front_axis"]), ("+z", "-y"))

    def test_a_lamp_hung_high_is_a_pendant_and_a_wall_cabinet_is_left_out(self):
        self.assertEqual(self.assets["sh3d-test-lamp"]["category"], "pendant_lamp")
        self.assertEqual(self.assets["sh3d-test-lamp"]["placement"], ["ceiling"])

    def test_copies_the_model_its_material_and_named_textures_only(self):
        files = sorted(p.name for p in (self.out / "sh3d-test-bedside").iterdir())
        self.assertEqual(files, ["asset.json", "cube.mtl", "cube.obj", "wood.png"])
        self.assertIn("outside the model's folder", self.stderr)
        self.assertIn("Ann Author", (self.out / "ATTRIBUTION.md").read_text())
        self.assertEqual((self.out / "LICENSE-Test.txt").read_text(), "the test licence")


if __name__ == "__main__":
    unittest.main()
