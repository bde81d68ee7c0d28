"""wildslam: the paper's reference SLAM, DPVO-style patch visual odometry on the CPU.

``graph`` holds the patch graph the ``frontend`` (correspondence estimators)
and the ``backend`` (Schur-complement bundle adjustment) share; ``vo`` holds
one model's VO (``PatchVO``); ``slam`` wires everything into the ``wildslam``
reconstructor; ``sweep`` runs the VO over an ordered list of frames (forward,
or backward) and relocalises lost frames (``relocalize``); ``bridge`` registers the frames before a model's start and in
gaps by a backward pass; ``merge`` joins models that see each other's places;
``loops`` closes loops inside a model; ``working`` scales frames to the VO's
working size; ``config`` documents every parameter with its DPVO/paper value.
"""
