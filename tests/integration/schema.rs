//! The codeless StereoCameraAPI schema: pxr knows it, with its fallbacks,
//! exactly when the plugin is on PXR_PLUGINPATH_NAME.

use std::process::Command;

use crate::util::*;

fn check(plugin_path: Option<&str>) -> (i32, String) {
    let mut cmd = Command::new(python());
    cmd.arg(root().join("tests/support/check_schema.py")).env_remove("PXR_PLUGINPATH_NAME");
    if let Some(p) = plugin_path {
        cmd.env("PXR_PLUGINPATH_NAME", p);
    }
    let o = cmd.output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr))
}

#[test]
fn pxr_knows_the_schema_and_its_fallbacks() {
    let plugin = root().join("schemas/StereoCameraAPI");
    let (code, out) = check(Some(plugin.to_str().unwrap()));
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("fallbacks read back"), "{out}");
}

#[test]
fn the_schema_check_fails_without_the_plugin() {
    let (code, _) = check(None);
    assert_ne!(code, 0, "the schema check must not pass when pxr cannot see the plugin");
}
