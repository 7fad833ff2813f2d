"""The rig's split over CAN: the real-time actor on the DSP, the learner on the ECD.

``co3620.dbc`` is the protocol (documented frame by frame in README.md); ``protocol`` encodes
and decodes it with cantools; ``dsp`` emulates the DSP on the twin; ``ecd`` is the learner;
``transitions`` and ``weights`` are the two halves of the traffic; ``bus`` models a 1 Mbit/s
bus in simulated time under python-can's virtual interface, ``faults`` injects faults; ``link``
trains through all of it (``python -m twin.train --link can``), ``log_parts`` writes its bus log;
``bench`` measures it.
"""
