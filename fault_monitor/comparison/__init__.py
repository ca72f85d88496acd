"""The classifier comparison as a library: the runs behind bench/compare_methods.py and bench/sweep_window.py.

One module per concern:

    settings   the fixed choices (protocols, inputs (a)..(e), training recipes) and where things live
    store      window sets built once per (protocol, N1, input), kept on disk; the calibrations
    runs       one cached training run: fit, test predictions, figures; loading it back
    scores     the figures of a run's predictions: plain, observable, set-valued; the physical ceiling
    stages     the stages: methods per protocol, variants, seeds, lr, timing, the combined report
    noise      white noise at SNR 30/20/10 dB: on the classifier input, and on the raw measured streams
    sweep      the window length N1, replayed online through MonitorPipeline
    tables     markdown and CSV writers (each file says the command, date, machine, load)
    plots      the figures

The classifier registry is `fault_monitor.classifiers.METHODS`. Nothing here imports ROS.
"""
