"""The reference models' pipeline: scripted demos (:mod:`.demos`), training the candle
policies and PANets (:mod:`.train`), the whole rebuild and its report
(:mod:`.build_reference`, PANet's noise ceiling :mod:`.label_noise`)."""
