"""Check that pxr loads the usdStereo codeless schema plugin (StereoCameraAPI).

This is the acceptance check for schemas/StereoCameraAPI/ (schema.usda,
generatedSchema.usda, plugInfo.json). It asks pxr itself, not the files: the
schema registry must know StereoCameraAPI as a single-apply API schema that
can only be applied to Camera prims, a Camera in an in-memory stage must
accept it (ApplyAPI / AddAppliedSchema, then HasAPI), the fallbacks,
allowedTokens and docs must read back, and a non-Camera prim must be refused
by CanApplyAPI.

Run from the repository root:

    PXR_PLUGINPATH_NAME=/work/main/schemas/StereoCameraAPI \
        .venv/bin/python tests/support/check_schema.py

It prints one line per check and exits 0 when all pass; on the first failure
it prints "FAIL: ..." and exits 1. Without PXR_PLUGINPATH_NAME naming the
plugin folder (the StereoCameraAPI folder itself, or its plugInfo.json), the
schema is unknown to pxr and the check fails: that is intended.
"""

import math
import os
import struct
import sys

SCHEMA = "StereoCameraAPI"
TYPE_NAME = "UsdStereoStereoCameraAPI"
PLUGIN_NAME = "usdStereo"

# name -> (value type, variability, fallback or None, allowedTokens or None)
# The names are the contract with users' shots (docs/CONTRACT.md §Stereo camera input
# and "Output contract").
EXPECTED = {
    "stereo:interaxial": ("float", "varying", None, None),
    "stereo:convergenceDistance": ("float", "varying", None, None),
    "stereo:convergenceMode": ("token", "uniform", "offAxis",
                               ["offAxis", "toeIn", "parallel"]),
    "stereo:screenWidth": ("float", "varying", 10.0, None),
    "stereo:maxPositiveParallax": ("float", "varying", 0.065, None),
    "stereo:maxNegativeParallax": ("float", "varying", None, None),
    "stereo:pivot": ("token", "uniform", "center", ["center", "left", "right"]),
    # outputs written per frame by `usdstereo annotate`
    "stereo:maxParallaxDistance": ("float", "varying", None, None),
    "stereo:window:leftDepth": ("float", "varying", None, None),
    "stereo:window:rightDepth": ("float", "varying", None, None),
}


class CheckFailed(Exception):
    pass


def ok(message):
    print("ok   " + message)


def require(condition, message):
    if not condition:
        raise CheckFailed(message)


def as_float32(value):
    return struct.unpack("f", struct.pack("f", value))[0]


def same_value(actual, expected):
    if isinstance(expected, float):
        return (isinstance(actual, float) and math.isfinite(actual)
                and actual == as_float32(expected))
    return actual == expected


def run_checks():
    from pxr import Plug, Sdf, Tf, Usd, UsdGeom

    plugin_path = os.environ.get("PXR_PLUGINPATH_NAME", "")

    # 1. the plugin itself
    plugin = Plug.Registry().GetPluginWithName(PLUGIN_NAME)
    require(plugin is not None,
            "plugin %r is not registered with pxr (PXR_PLUGINPATH_NAME=%r; it "
            "must name the schemas/StereoCameraAPI folder itself, as an "
            "absolute path)" % (PLUGIN_NAME, plugin_path))
    require(plugin.isResource,
            "plugin %r is not a resource (codeless) plugin" % PLUGIN_NAME)
    ok("plugin %s registered from %s" % (PLUGIN_NAME, plugin.path))

    # 2. the schema registry knows the type as a single-apply API schema
    tf_type = Usd.SchemaRegistry.GetTypeFromSchemaTypeName(SCHEMA)
    require(tf_type != Tf.Type.Unknown,
            "Usd.SchemaRegistry does not know the schema type name %r" % SCHEMA)
    require(tf_type.typeName == TYPE_NAME,
            "%r maps to TfType %r, expected %r"
            % (SCHEMA, tf_type.typeName, TYPE_NAME))
    ok("schema registry maps %s to TfType %s" % (SCHEMA, TYPE_NAME))

    kind = Usd.SchemaRegistry.GetSchemaKind(SCHEMA)
    require(kind == Usd.SchemaKind.SingleApplyAPI
            and Usd.SchemaRegistry.IsAppliedAPISchema(tf_type),
            "%s has schema kind %s, expected SingleApplyAPI" % (SCHEMA, kind))
    ok("%s is a single-apply API schema" % SCHEMA)

    registry = Usd.SchemaRegistry()
    only_to = list(registry.GetAPISchemaCanOnlyApplyToTypeNames(SCHEMA))
    require(only_to == ["Camera"],
            "apiSchemaCanOnlyApplyTo is %r, expected ['Camera']" % only_to)
    ok("apiSchemaCanOnlyApplyTo is ['Camera']")

    # 3. the prim definition: property names, types, variability, docs
    definition = registry.FindAppliedAPIPrimDefinition(SCHEMA)
    require(definition is not None,
            "no applied API prim definition for %s (generatedSchema.usda not "
            "found or not loaded?)" % SCHEMA)
    names = set(definition.GetPropertyNames())
    require(names, "the %s prim definition has no properties: is %s "
            "readable and does it hold class \"%s\"?"
            % (SCHEMA, os.path.join(plugin.resourcePath, "generatedSchema.usda"),
               SCHEMA))
    missing = sorted(set(EXPECTED) - names)
    extra = sorted(names - set(EXPECTED))
    require(not missing, "schema lacks properties %s" % ", ".join(missing))
    require(not extra, "schema has unexpected properties %s" % ", ".join(extra))
    ok("schema defines exactly the %d contract properties" % len(EXPECTED))

    require(definition.GetDocumentation().strip(),
            "%s has no documentation" % SCHEMA)
    for name, (type_name, variability, _, _) in sorted(EXPECTED.items()):
        attr_def = definition.GetAttributeDefinition(name)
        require(attr_def, "%s is not an attribute in the schema" % name)
        require(str(attr_def.GetTypeName()) == type_name,
                "%s has type %s, expected %s"
                % (name, attr_def.GetTypeName(), type_name))
        want = (Sdf.VariabilityUniform if variability == "uniform"
                else Sdf.VariabilityVarying)
        require(attr_def.GetVariability() == want,
                "%s is not %s" % (name, variability))
        doc = definition.GetPropertyDocumentation(name)
        require(doc.strip(), "%s has no documentation" % name)
    ok("every property has its type, variability and a non-empty doc")

    # 4. a Camera prim accepts the schema
    stage = Usd.Stage.CreateInMemory()
    cam = UsdGeom.Camera.Define(stage, "/Rig").GetPrim()
    can = cam.CanApplyAPI(SCHEMA)
    require(bool(can), "CanApplyAPI(%s) is false on a Camera: %s"
            % (SCHEMA, getattr(can, "whyNot", "")))
    ok("CanApplyAPI(%s) is true on a Camera" % SCHEMA)
    require(cam.ApplyAPI(SCHEMA), "ApplyAPI(%s) failed on a Camera" % SCHEMA)
    require(cam.HasAPI(SCHEMA), "HasAPI(%s) is false after ApplyAPI" % SCHEMA)
    require(SCHEMA in cam.GetAppliedSchemas(),
            "GetAppliedSchemas() lacks %s after ApplyAPI" % SCHEMA)
    ok("ApplyAPI(%s) on a Camera, then HasAPI is true" % SCHEMA)

    cam2 = UsdGeom.Camera.Define(stage, "/Rig2").GetPrim()
    require(cam2.AddAppliedSchema(SCHEMA),
            "AddAppliedSchema(%s) failed on a Camera" % SCHEMA)
    require(cam2.HasAPI(SCHEMA),
            "HasAPI(%s) is false after AddAppliedSchema" % SCHEMA)
    ok("AddAppliedSchema(%s) on a Camera, then HasAPI is true" % SCHEMA)

    # 5. fallbacks and allowedTokens read back through the composed stage
    for name, (_, _, fallback, allowed) in sorted(EXPECTED.items()):
        attr = cam.GetAttribute(name)
        require(attr.IsValid(),
                "%s is not a (builtin) attribute of the applied Camera" % name)
        require(not attr.HasAuthoredValue(),
                "%s has an authored value on a fresh Camera" % name)
        value = attr.Get()
        if fallback is None:
            require(value is None,
                    "%s should have no fallback, reads %r" % (name, value))
        else:
            require(same_value(value, fallback),
                    "%s fallback reads %r, expected %r" % (name, value, fallback))
        if allowed is not None:
            tokens = list(attr.GetMetadata("allowedTokens") or [])
            require(tokens == allowed,
                    "%s allowedTokens are %r, expected %r"
                    % (name, tokens, allowed))
    ok("fallbacks read back: convergenceMode offAxis, pivot center, "
       "screenWidth 10.0, maxPositiveParallax 0.065 (float)")
    ok("no fallback on interaxial, convergenceDistance, maxNegativeParallax "
       "and the three outputs")
    ok("allowedTokens: convergenceMode [offAxis, toeIn, parallel], "
       "pivot [center, left, right]")

    # 6. authored and animated values win over the fallbacks
    cam.GetAttribute("stereo:screenWidth").Set(2.5)
    interaxial = cam.GetAttribute("stereo:interaxial")
    interaxial.Set(0.06, 1.0)
    interaxial.Set(0.10, 11.0)
    require(cam.GetAttribute("stereo:screenWidth").Get() == 2.5,
            "authored stereo:screenWidth does not read back")
    mid = interaxial.Get(6.0)
    require(mid is not None and abs(mid - 0.08) < 1e-6,
            "time-sampled stereo:interaxial reads %r at frame 6, expected "
            "0.08 (linear interpolation)" % mid)
    ok("authored screenWidth and time-sampled interaxial read back")

    # 7. non-Camera prims are refused
    for type_name in ("Xform", "Mesh", ""):
        path = "/Not" + (type_name or "Typed")
        prim = stage.DefinePrim(path, type_name)
        can = prim.CanApplyAPI(SCHEMA)
        require(not bool(can),
                "CanApplyAPI(%s) is true on a %s prim"
                % (SCHEMA, type_name or "typeless"))
    ok("CanApplyAPI(%s) is false on Xform, Mesh and typeless prims (%s)"
       % (SCHEMA, getattr(can, "whyNot", "")))


def main():
    try:
        run_checks()
    except CheckFailed as failure:
        print("FAIL: %s" % failure)
        return 1
    except Exception as error:  # a pxr error (Tf.ErrorException) or import error
        message = " ".join(str(error).split())
        print("FAIL: %s: %s" % (type(error).__name__, message))
        return 1
    print("all checks passed: pxr knows %s" % SCHEMA)
    return 0


if __name__ == "__main__":
    sys.exit(main())
