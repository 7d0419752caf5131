#!/bin/sh
# Remakes UsdStereoSans.ttf, the font every picture's text is drawn with
# (src/picture/text.rs): DejaVu Sans 2.37 cut to the characters the pictures
# use, without kerning, layout tables or hinting (so the PNG, drawn by
# ab_glyph, and the SVG, drawn by the browser, place the same glyphs at the
# same advances), and renamed as the Bitstream Vera licence asks of modified
# versions (LICENSE). Its hhea ascent - descent is set to 1.24 em: ab_glyph
# scales a glyph so that ascent - descent is the size it is given, while
# plotters' SVG back end writes font-size = size / 1.24, so both then draw the
# same em (the font's design is unchanged). Not part of the build: run by hand when a picture needs
# a new character, then commit the font.
#
#   sh assets/fonts/make-subset.sh [/path/to/DejaVuSans.ttf]
set -eu
SOURCE=${1:-/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf}
HERE=$(cd "$(dirname "$0")" && pwd)
VENV=$(mktemp -d /tmp/fontvenv.XXXXXX)
trap 'rm -rf "$VENV"' EXIT
python3 -m venv "$VENV"
"$VENV/bin/pip" install -q --disable-pip-version-check fonttools==4.55.3
# ASCII, then ° µ · × μ – — … − ∞ ≤ ≥.
"$VENV/bin/pyftsubset" "$SOURCE" \
  --unicodes="U+0020-007E,U+00B0,U+00B5,U+00B7,U+00D7,U+03BC,U+2013,U+2014,U+2026,U+2212,U+221E,U+2264,U+2265" \
  --layout-features='' --drop-tables+=kern,GPOS,GSUB,GDEF,FFTM,MATH \
  --no-hinting --desubroutinize --name-IDs='*' --output-file="$VENV/subset.ttf"
"$VENV/bin/python" - "$VENV/subset.ttf" "$HERE/UsdStereoSans.ttf" <<'PY'
import sys
from fontTools.ttLib import TTFont
font = TTFont(sys.argv[1])
renamed = {1: "UsdStereo Sans", 3: "UsdStereo Sans (subset of DejaVu Sans 2.37)", 4: "UsdStereo Sans",
           5: "Version 2.37 subset", 6: "UsdStereoSans", 16: "UsdStereo Sans"}
# 2025 + 515 = 2540 units = 1.2402 em of 2048 units (DejaVu's own: 1901 + 483).
font["hhea"].ascent, font["hhea"].descent = 2025, -515
for record in font["name"].names:
    if record.nameID in renamed:
        record.string = renamed[record.nameID]
font.save(sys.argv[2])
PY
