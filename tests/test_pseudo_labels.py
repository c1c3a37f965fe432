"""Pseudo-labels: which detections become training boxes, and fine-tuning with them beside the
labelled captures."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from models.detector import Detection
from models.protocol import fine_tune
from models import ModelError
from models.data import Sample
from models.pseudo_labels import DOUBT_SCORE, pseudo_sample, pseudo_samples
from tests.test_protocol import TINY, tiny_general, weights
from tests.test_train import scene

torch.set_num_threads(1)

IMAGE = np.zeros((96, 128, 3), np.uint8)


def door(score: float, status: int = 0, x1: float = 10, x2: float = 40) -> Detection:
    return Detection(x1, 5, x2, 90, status, score)


def test_confident_detections_become_boxes_with_their_status_clipped_to_the_image():
    made = pseudo_sample(IMAGE, (96, 128), [door(0.95, 1, x1=-6, x2=30), door(0.8, 0, x1=60, x2=140),
                                            door(0.1)], 0.7, "c7")
    assert made.image_id == "c7" and made.image is IMAGE
    assert made.boxes.tolist() == [[0, 5, 30, 90], [60, 5, 128, 90]]
    assert made.labels.tolist() == [1, 0]            # each box keeps the status the model gave it


def test_a_capture_with_a_doubtful_detection_is_left_out():
    assert pseudo_sample(IMAGE, (96, 128), [door(0.95), door(DOUBT_SCORE)], 0.7) is None
    assert pseudo_sample(IMAGE, (96, 128), [door(0.69)], 0.7) is None
    # Below the doubt band a detection is noise: the capture is a door-free sample.
    empty = pseudo_sample(IMAGE, (96, 128), [door(DOUBT_SCORE - 0.01)], 0.7)
    assert empty.boxes.shape == (0, 4) and empty.labels.shape == (0,)


def test_a_box_thinner_than_two_pixels_after_clipping_is_dropped():
    made = pseudo_sample(IMAGE, (96, 128), [door(0.9, x1=127, x2=200), door(0.9)], 0.7)
    assert made.boxes.tolist() == [[10, 5, 40, 90]]


def test_a_recipe_asking_for_a_rule_no_longer_offered_is_refused():
    from models.recipes import Recipe

    assert Recipe.from_dict({"pseudo_rule": "confident"}) == Recipe()
    with pytest.raises(ModelError, match="pseudo_rule 'mirrored' is no longer offered"):
        Recipe.from_dict({"pseudo_rule": "mirrored"})


@pytest.mark.parametrize("min_score", [0.0, 0.45, 1.01])
def test_pseudo_samples_are_the_detectors_own_predictions(min_score):
    detector, images = tiny_general(seed=3), [scene(40 + i) for i in range(5)]
    predicted = detector.predict_batch([s.rgb() for s in images], DOUBT_SCORE)
    expected = [pseudo_sample(s.image, s.rgb().shape[:2], found, min_score, s.image_id)
                for s, found in zip(images, predicted)]
    expected = [e for e in expected if e is not None]
    made = pseudo_samples(detector, images, min_score=min_score)
    assert [m.image_id for m in made] == [e.image_id for e in expected]
    assert all(np.array_equal(m.boxes, e.boxes) and np.array_equal(m.labels, e.labels)
               for m, e in zip(made, expected))
    # The labelled boxes of the input play no part: only the model's detections do.
    assert all(not np.array_equal(m.boxes, s.boxes) for m, s in zip(made, images) if len(s.boxes))


def test_fine_tuning_takes_the_pseudo_labels_at_their_share_of_every_batch(tmp_path):
    general, labelled = tiny_general(), [scene(i) for i in range(4)]
    pseudo = [scene(20 + i) for i in range(3)]
    recipe = TINY.with_(batch_size=4, pseudo_share=0.5)
    steps = []
    with_pseudo = fine_tune(general, labelled, recipe, tmp_path / "a", pseudo=pseudo,
                            callback=lambda p: steps.append(p.step) if not p.epoch_done else None)
    assert steps == [1, 2]                       # two labelled captures a batch: still one pass over them
    assert with_pseudo.meta["pseudo_images"] == 3 and with_pseudo.meta["recipe"]["mixed_share"] == 0.5
    assert "mixed_images" not in with_pseudo.meta
    alone = fine_tune(general, labelled, recipe, tmp_path / "b")
    assert not all(torch.equal(a, b) for a, b in zip(weights(with_pseudo), weights(alone)))
    # With pseudo_share 0 pseudo-labels given are not used.
    off = fine_tune(general, labelled, TINY.with_(batch_size=4, pseudo_share=0.0), tmp_path / "c", pseudo=pseudo)
    plain = fine_tune(general, labelled, TINY.with_(batch_size=4), tmp_path / "d")
    assert all(torch.equal(a, b) for a, b in zip(weights(off), weights(plain)))


def test_pseudo_labels_without_statuses_train_their_doors_but_not_which_status(tmp_path):
    general, labelled = tiny_general(), [scene(i) for i in range(4)]
    pseudo = [scene(20 + i) for i in range(3)]
    swapped = [Sample(s.image, s.boxes, 1 - s.labels, s.image_id) for s in pseudo]   # closed <-> open
    recipe = TINY.with_(batch_size=4, pseudo_share=0.5)

    def tuned(folder, samples, statuses):
        return weights(fine_tune(general, labelled, recipe.with_(pseudo_statuses=statuses), tmp_path / folder,
                                 pseudo=samples))

    assert not all(torch.equal(a, b) for a, b in zip(tuned("a", pseudo, True), tuned("b", swapped, True)))
    doors = tuned("c", pseudo, False)
    assert all(torch.equal(a, b) for a, b in zip(doors, tuned("d", swapped, False)))
    # Their boxes still train: not the same as without them.
    alone = weights(fine_tune(general, labelled, recipe, tmp_path / "e"))
    assert not all(torch.equal(a, b) for a, b in zip(doors, alone))


@pytest.mark.parametrize("student", ["general", "teacher"])
def test_a_student_starts_from_the_weights_the_recipe_names(tmp_path, student):
    from app.worker.compute import qualify_samples

    general, labelled = tiny_general(), [scene(i) for i in range(4)]
    others, test = [scene(20 + i) for i in range(4)], [scene(30)]
    recipe = TINY.with_(epochs=2, batch_size=2, pseudo_share=0.5, pseudo_min_score=0.0, pseudo_student=student)
    made, _ = qualify_samples(general, labelled, test, recipe, tmp_path / "job", seed=0, threads=1,
                              report=lambda step: None, unlabelled=others)
    # The same steps by hand: a teacher from the GD, its pseudo-labels, a student from `student`.
    teacher = fine_tune(general, labelled, recipe.with_(pseudo_share=0.0), tmp_path / "teacher")
    pseudo = pseudo_samples(teacher, others, min_score=0.0)
    start = teacher if student == "teacher" else general
    by_hand = fine_tune(start, labelled, recipe, tmp_path / "student", pseudo=pseudo)
    assert all(torch.equal(a, b) for a, b in zip(weights(made), weights(by_hand)))
    other = fine_tune(general if student == "teacher" else teacher, labelled, recipe, tmp_path / "other", pseudo=pseudo)
    assert not all(torch.equal(a, b) for a, b in zip(weights(made), weights(other)))


def test_a_given_teacher_is_the_first_rounds_teacher(tmp_path):
    # The experiments hand self_train a kept teacher; the worker's job trains its own: one path.
    from app.worker.compute import qualify_samples
    from models.self_training import self_train

    general, labelled = tiny_general(), [scene(i) for i in range(4)]
    others, test = [scene(20 + i) for i in range(4)], [scene(30)]
    recipe = TINY.with_(epochs=2, batch_size=2, pseudo_share=0.5, pseudo_min_score=0.0, pseudo_student="teacher")
    made, _ = qualify_samples(general, labelled, test, recipe, tmp_path / "job", seed=0, threads=1,
                              report=lambda step: None, unlabelled=others)
    teacher = fine_tune(general, labelled, recipe.with_(pseudo_share=0.0), tmp_path / "kept")
    given = self_train(general, labelled, others, recipe, tmp_path / "experiment", teacher=teacher)
    assert all(torch.equal(a, b) for a, b in zip(weights(made), weights(given)))
    assert not (tmp_path / "experiment" / "teacher").exists()
    assert given.meta["pseudo_images"] == made.meta["pseudo_images"] and given.meta["pseudo_boxes"] >= 0


def test_an_unknown_student_is_refused_before_any_training(tmp_path):
    from app.worker.compute import qualify_samples

    recipe = TINY.with_(pseudo_share=0.5, pseudo_student="scratch")
    with pytest.raises(ModelError, match="pseudo_student 'scratch'; use one of general, teacher"):
        qualify_samples(tiny_general(), [scene(0)], [scene(30)], recipe, tmp_path, seed=0, threads=1,
                        report=lambda step: None, unlabelled=[scene(20)])
    assert not (tmp_path / "teacher").exists()


@pytest.mark.parametrize("rounds, ends", [
    (1, [("teacher", 0.167), ("teacher", 0.333), ("student", 0.667), ("student", 1.0)]),
    (2, [("teacher", 0.1), ("teacher", 0.2), ("student", 0.4), ("student", 0.6), ("student2", 0.8),
         ("student2", 1.0)]),
])
def test_self_training_reports_one_progress_bar_over_teacher_and_students(tmp_path, rounds, ends):
    from app.worker.compute import TRAINING_SHARE, qualify_samples

    labelled, others, test = [scene(i) for i in range(4)], [scene(20 + i) for i in range(4)], [scene(30)]
    recipe = TINY.with_(epochs=2, batch_size=2, pseudo_share=0.5, pseudo_min_score=0.0, pseudo_rounds=rounds)
    steps = []
    detector, evaluation = qualify_samples(tiny_general(), labelled, test, recipe, tmp_path, seed=0, threads=1,
                                           report=steps.append, unlabelled=others)
    training = [s for s in steps if s.epoch is not None]
    fractions = [s.fraction for s in training]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(TRAINING_SHARE)
    # The teacher's 2 epochs take 2 steps each, every student's 4 (half of each batch is pseudo-labels).
    assert [(s.checkpoint, round(s.fraction / TRAINING_SHARE, 3)) for s in training if s.checkpointed] == [
        (f"{folder}/last.pt", at) for folder, at in ends]
    assert all((tmp_path / folder / "last.pt").is_file() for folder, _ in ends)
    assert detector.meta["pseudo_images"] == detector.meta["unlabelled_images"] == 4
    assert evaluation["images"] == 1
