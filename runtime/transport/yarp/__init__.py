"""graspaff over YARP, the iCub's middleware: a name server client, the tcp and text
carriers, Bottles, and the ports ``graspaff serve --yarp NAME`` opens (docs/yarp.md).
Standard library only: no YARP library at run time."""
