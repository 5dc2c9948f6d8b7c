"""Segmenters, shape features, motion and the plant tracker."""
