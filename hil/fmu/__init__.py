"""The plant as an FMI 2.0 co-simulation FMU (pythonfmu), for other tools' masters.

``export`` builds the FMU (``inpipe export-fmu``); ``inpipe_plant`` is its slave, copied
into the FMU at export, which runs the installed ``sim_plant`` inside the importing
tool's Python; ``config`` is what the two share (the resource file), ``variables`` the
FMU's variables with units and descriptions. Nothing here knows about CAN
(docs/fmu.md).
"""
