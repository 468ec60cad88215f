"""The hopper graph's runtime, shared by every node: the node main and its hot loop
(:mod:`hopper_runtime.node`, :mod:`hopper_runtime.loop`), CPU placement and scheduling
(:mod:`hopper_runtime.sched`), and the contract messages' wire codecs
(:mod:`hopper_runtime.wire`, :mod:`hopper_runtime.codecs`)."""
