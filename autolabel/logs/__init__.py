"""Scene logs made from a source: a simulated drive through a World (`simulated`) and an
Argoverse 2 log directory (`av2`). They sit above `autolabel.io` (the MCAP writer), the map
readers and the simulator, which they combine; `autolabel.io` itself knows none of them."""
