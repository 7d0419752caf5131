#!/usr/bin/env python3
"""Starts the pxr bridge (`usdstereo_bridge`, PROTOCOL.md): the script the
Rust tool runs.

Python compiles the script it is given on every run and caches the
bytecode of imported modules only, so the bridge is imported from here:
compiling its 2,000 lines took 24 ms of every run. This file only moves the
protocol to its own file descriptors before pxr (or anything else with C
code that may print) loads (`protocol.claim_stdio`), then serves.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import protocol  # noqa: E402

STREAMS = protocol.claim_stdio()

import usdstereo_bridge  # noqa: E402

usdstereo_bridge.serve(STREAMS)
