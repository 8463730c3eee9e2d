"""The MuJoCo model of DONUT modules and collectives: parameter profiles (``params``), the module and
collective builders (``collective``), and reading the physical state back (``readback``)."""
