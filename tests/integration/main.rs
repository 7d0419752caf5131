//! Integration tests: the real `usdstereo` binary on real stages, with what it
//! writes read back through pxr (the project's virtualenv) and compared with
//! an independent exact reference (`tests/support/reference.py`).
//!
//! One test binary, as ripgrep does; each concept has its own module.

mod annotate;
mod city;
mod city_keepout;
mod bad_input;
mod check;
mod detect;
mod farm;
mod hardening;
mod properties;
mod review;
mod schema;
mod util;
