"""Tests of safefilter.tools."""
