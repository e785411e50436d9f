"""Synthetic training data (PHORHUM §3.3): clothed Anny people rendered with THE camera.

Pipeline: ``subject`` (Anny shape + ``pose`` + ``garments`` + ``textures``) -> ``scene``
(placement by ``framing``, union-of-components geometry queries) -> ``example`` (ray-cast
buffers, SH9 shading, labelled point samples) -> ``generate`` (shards, resume, workers) ->
``dataset`` (reader; the on-disk format is documented there). ``phorhum synth`` drives it.
"""
