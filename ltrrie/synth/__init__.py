"""Procedural demo homes and small synthetic fixtures (tests, benches, trying the site)."""
