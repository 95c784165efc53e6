"""Makes the playground's bundled samples (web/samples/) from the repository's test data.

Run from the repository root with any Python that has opencv-python-headless (bench/peers.py's
venv): python web/samples/make_samples.py. Downscaled with cv2.INTER_AREA, JPEG quality 90.
"""
import cv2

def save(name, img):
    cv2.imwrite(f"web/samples/{name}", img, [cv2.IMWRITE_JPEG_QUALITY, 90])

home = cv2.imread("tests/data/images/home.jpg")
save("home.jpg", cv2.resize(home, (256, 192), interpolation=cv2.INTER_AREA))
for side in ("L", "R"):
    im = cv2.imread(f"tests/data/middlebury-stereo/teddy/im{side}.png")
    h, w = im.shape[:2]
    save(f"teddy-{'left' if side == 'L' else 'right'}.jpg",
         cv2.resize(im, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
for i in ("10", "11"):
    im = cv2.imread(f"tests/data/middlebury-flow/RubberWhale/frame{i}_gray.png", cv2.IMREAD_GRAYSCALE)
    h, w = im.shape[:2]
    save(f"rubberwhale-{i}.jpg", cv2.resize(im, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
