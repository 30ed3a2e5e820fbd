"""Campaigns: many surveys of one TOML file, each the batch on that survey alone, run on Dask
(docs/campaign.md). No bpy."""
