"""The multi-modal channel model (paper Sec. IV-V): scatterers -> clusters -> CIR -> TVTF -> statistics.

Public API: ``somv2v.channel.api`` (``LinkChannel``, ``ChannelResult``, ``ChannelParams``).
Pure numpy / scipy; no torch, no transport.
"""
