"""Motion primitives (paper 3.2): pulse schedules as data (``schedules``), one physical trial and its
Monte Carlo (``trial``), and the search for reliable gear-like motion (``tune``)."""
