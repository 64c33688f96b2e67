"""The optimal-control oracle (``hil oracle``): the best the plant's own physics allow on a
scenario, against which a controller's run is measured."""
