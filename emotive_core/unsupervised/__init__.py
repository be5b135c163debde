"""Label-free scoring and self-supervised learning of motion from events (contrast maximisation).

Modules: `iwe` (image of warped events), `warp` (event warps by flow or by the NURBS trajectory),
`fwl` (flow-warp loss), `baseline` (best global translation), `loss` (self-supervised CMax loss),
`windows` (recordings cut into windows), `score` (per-window / per-recording scores and report),
`adapt` (`emotive-adapt`).
"""
