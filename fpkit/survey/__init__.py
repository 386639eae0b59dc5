"""Site-survey planning (thesis Ch. 3 and Sec. 5.2): floor graphs, the mutual-information
utility of survey walks (3.1.7)-(3.1.8), and planners that choose walks under a length budget."""
