//! Integration tests: the real `usdstereo` binary on real stages, with what it
//! writes read back through pxr (the project's virtualenv) and compared with
//! an independent exact reference (`tests/support/reference.py`).
//!
//! One test binary, as ripgrep does; each concept has its own module.

mod annotate;
mod city;
mod city_keepout;
mod bad_input;
mod blender;
mod check;
mod composition;
mod detect;
mod drawn;
mod farm;
mod faults;
mod fingerprint;
mod hardening;
mod outputs;
mod properties;
mod review;
mod rig;
mod schema;
mod util;
