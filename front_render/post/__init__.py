"""From raw renders to a published dataset: conversion per view, splits, merge, ray-cast outputs, the volume, publishing one immutable version."""
