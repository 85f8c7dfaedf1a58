"""Tests of safefilter.cruise."""
