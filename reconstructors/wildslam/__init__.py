"""wildslam: the paper's reference SLAM (part 1: DPVO-style patch visual odometry on the CPU).

``graph`` holds the patch graph the ``frontend`` (correspondence estimators)
and the ``backend`` (Schur-complement bundle adjustment) share; ``slam``
wires them into the ``wildslam`` reconstructor; ``config`` documents every
parameter with its DPVO/paper value.
"""
