"""Experiments: the paper's tables and Fig. 10 over seeds, with the baselines a user would compare.

``fil-experiment paper`` drives the whole pipeline in-process through the fil, sim and robot_client
libraries, with the same functions the cloud server's Celery tasks call for fusion
(``fil.fusion.label.fusion_label_batches``) and guide training (``fil.guide.guide_train``).
Never imports django or cloud_server.
"""
