"""somv2v: LiDAR-driven, real-time V2V channel modelling (Han et al., Synesthesia of Machines).

The algorithms live here, free of any transport: ``somv2v.world`` (scenario, scene, LiDAR,
ray tracing, dataset), ``somv2v.scar`` (features, SegNet, training, inference, metrics) and
``somv2v.channel`` (scatterers, CIR, statistics, fitting). Only ``somv2v.scar.segnet`` and
``somv2v.scar.train`` import torch.
"""

__version__ = "0.1.0"

# Physical constants and the radio set-up of the paper (Sec. II-B).
C = 299_792_458.0
FC = 28e9
BANDWIDTH = 2e9
WAVELENGTH = C / FC
