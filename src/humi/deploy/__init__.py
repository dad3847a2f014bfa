"""Deployment: the exported student on a simulated or real G1 (:mod:`.controller`,
:mod:`.sim`), fed by keypoint chunks (:mod:`.oracle` replays a demonstration as chunks)."""
