"""Shared core: records, frames, layout, io, errors, plugins, options; imports nothing else of ltrrie."""
