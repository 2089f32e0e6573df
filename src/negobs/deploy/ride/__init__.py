"""`negobs ride`: the whole perception loop on a recording or a live camera, frame by frame.

Deployable: imports onnxruntime, numpy, OpenCV (and Open3D through negobs.deploy.geometry), never
torch, negobs.pipeline.training or negobs.pipeline.synth.
"""
