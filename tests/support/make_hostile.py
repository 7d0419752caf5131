"""Makes hostile inputs too big to commit, for tests/integration/hardening.rs.

    make_hostile.py time-samples OUT.usdc N

A valid StereoCameraAPI shot (frames 1-3) whose `stereo:interaxial` has N
time samples (at times 0 .. N-1, all 0.065), written as .usdc.
"""
import sys

from pxr import Sdf


def time_samples(out, n):
    layer = Sdf.Layer.CreateNew(out, args={"format": "usdc"})
    layer.startTimeCode, layer.endTimeCode = 1, 3
    layer.pseudoRoot.SetInfo("upAxis", "Y")
    layer.pseudoRoot.SetInfo("metersPerUnit", 1.0)
    world = Sdf.CreatePrimInLayer(layer, "/World")
    world.specifier, world.typeName = Sdf.SpecifierDef, "Xform"
    cam = Sdf.CreatePrimInLayer(layer, "/World/Cam")
    cam.specifier, cam.typeName = Sdf.SpecifierDef, "Camera"
    cam.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["StereoCameraAPI"]))
    for name, value in (("focalLength", 35.0), ("horizontalAperture", 36.0), ("verticalAperture", 20.25),
                        ("stereo:convergenceDistance", 5.0)):
        Sdf.AttributeSpec(cam, name, Sdf.ValueTypeNames.Float).default = value
    rng = Sdf.AttributeSpec(cam, "clippingRange", Sdf.ValueTypeNames.Float2)
    rng.default = (0.1, 1000.0)
    ia = Sdf.AttributeSpec(cam, "stereo:interaxial", Sdf.ValueTypeNames.Float)
    path = ia.path
    with Sdf.ChangeBlock():
        for i in range(n):
            layer.SetTimeSample(path, float(i), 0.065)
    if not layer.Save():
        sys.exit("make_hostile.py: saving failed")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "time-samples":
        time_samples(sys.argv[2], int(sys.argv[3]))
    else:
        sys.exit(__doc__)
