"""Tests of safefilter.core."""
