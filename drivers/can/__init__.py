"""The CAN side, lowest module first: the DBC (``dbc``), end-to-end protection (``e2e``), the
codec (``layout``, ``reference``, ``compiled``, ``codec``), the receiver and transmitter
policies (``receiver``, ``transmitter``) and bus access (``busconfig``, ``buserror``, ``stamps``,
``bus``, ``sender``, ``source``). docs/protocol.md is the specification they implement."""
