"""The dense auxiliary loss: which cell learns which door, and that it teaches the encoder."""
import torch

from models.dense import DenseHead, assign, cell_centres, dense_loss


def test_cell_centres_are_fractions_of_each_image_not_of_the_padded_batch():
    mask = torch.zeros(2, 64, 64, dtype=torch.bool)
    mask[1, :, 32:] = True  # the second image is half as wide
    x, y = cell_centres(mask, 2, 2)
    assert torch.allclose(x[0], torch.tensor([0.25, 0.75, 0.25, 0.75]))
    assert torch.allclose(x[1], torch.tensor([0.5, 1.5, 0.5, 1.5]))  # right cells lie on padding
    assert torch.allclose(y[1], torch.tensor([0.25, 0.25, 0.75, 0.75]))


def test_cells_take_the_smallest_box_around_them_and_every_box_gets_a_cell():
    px = torch.tensor([0.1, 0.3, 0.5, 0.7, 0.9])
    py = torch.full((5,), 0.5)
    boxes = torch.tensor([[0.0, 0.0, 0.6, 1.0],     # a big door around cells 0, 1, 2
                          [0.2, 0.2, 0.4, 0.8],     # a nested small one around cell 1
                          [0.79, 0.4, 0.81, 0.6]])  # a thin side view between cell centres
    owner = assign(px, py, boxes)
    assert owner.tolist() == [0, 1, 0, -1, 2]


def test_no_boxes_means_all_background():
    assert assign(torch.rand(6), torch.rand(6), torch.zeros(0, 4)).tolist() == [-1] * 6


def test_the_head_learns_door_cells_and_their_boxes():
    torch.manual_seed(0)
    h = w = 4
    mask = torch.zeros(1, 32, 32, dtype=torch.bool)
    target = {"boxes": torch.tensor([[0.25, 0.5, 0.5, 1.0]]), "labels": torch.tensor([1])}  # cx,cy,w,h
    memory = torch.randn(1, h * w, 16)
    head = DenseHead(16)
    optimizer = torch.optim.Adam(head.parameters(), lr=1e-2)
    first = None
    for _ in range(150):
        logits, ltrb = head(memory)
        loss = dense_loss(logits, ltrb, mask, (h, w), [target])
        first = first if first is not None else loss.item()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < 0.2 * first
    logits, ltrb = head(memory)
    classes = logits.argmax(-1).reshape(h, w)
    assert (classes[:, :2] == 1).all() and (classes[:, 2:] == 2).all()  # open door on the left half
    # The door cell at (row 1, col 0) predicts the box's sides from its centre (0.125, 0.375).
    l, t, r, b = ltrb[0, 4].tolist()
    assert abs((0.125 - l) - 0.0) < 0.05 and abs((0.125 + r) - 0.5) < 0.05
    assert abs((0.375 - t) - 0.0) < 0.05 and abs((0.375 + b) - 1.0) < 0.05


def test_small_detr_with_the_dense_head_trains_it_and_drops_it_at_inference():
    from models.criterion import build_criterion
    from models.detector import Detector

    torch.manual_seed(0)
    detector = Detector.build(Detector.build("small").config.with_(dense_aux=True, input_short=64, input_max=96))
    model = detector.model.train()
    x, mask = torch.randn(2, 3, 64, 96), torch.zeros(2, 64, 96, dtype=torch.bool)
    targets = [{"boxes": torch.tensor([[0.3, 0.5, 0.2, 0.8]]), "labels": torch.tensor([0])},
               {"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.long)}]
    out = model(x, mask)
    assert out["dense_outputs"]["logits"].shape[:2] == out["dense_outputs"]["ltrb"].shape[:2]
    losses = build_criterion(2, 10, aux_loss=True)(out, targets)
    assert losses["loss_dense"] > 0
    losses["loss"].backward()
    assert model.dense_head.cls[0].weight.grad.abs().sum() > 0
    assert model.backbone[0].body.conv1.weight.grad.abs().sum() > 0  # it reaches the backbone
    model.eval()
    with torch.no_grad():
        assert "dense_outputs" not in model(x, mask)
