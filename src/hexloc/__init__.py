"""hexloc: TDoA-based UAV self-localization from ground nodes on a hexagonal grid."""

__version__ = "0.1.0"
